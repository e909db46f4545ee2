"""Train MaskablePPO (sb3-contrib) on the target env's random worlds; training side only.

The env is ``planners.dqn.target_env.TargetEnv`` with the settings of the shipped ``dqn-target``
run (efficiency reward, energy price 0.01, drop penalty 3, 4 h windows, half of them ending at
the horizon, a world reused for 3 episodes) and ``hover=None`` (hover allowed or not per world).
``MaskedEnv`` is a thin wrapper that

* offers ``action_masks()`` (the env's own safety mask, ``info["action_mask"]``), which MaskablePPO
  reads before every action, and
* chooses each episode as ``planners.dqn.train.Trainer`` does: one generator,
  ``SeedSequence(seed).spawn(3)[2]``, shared by all envs, draws the episode seed and, every
  ``world_episodes`` episodes, a new world key (``options["world"]``). Started in the same order,
  the DQN trainer's and this run's envs play the same first worlds and seeds.

Discounting (an SMDP step is one macro of 1 to ~4M+17 slots, recharges included). PPO's GAE
discounts per step, so it cannot take ``gamma ** elapsed_slots`` per transition the way our DQN
does. We keep PPO's per-step discount and give it the macro's plain (undiscounted) sum of slot
rewards; ``gamma`` is per macro, 0.99 by default, which is the DQN's per-slot 0.999 over a macro
of ~10 slots. ``log.csv`` records the mean simulated slots per macro so the equivalence can be
checked for a run (docs/ppo.md).

    python -m planners.ppo.train --steps 100000 --seed 2 --out runs/ppo-s2
writes ``ppo.zip`` (SB3), ``run.json`` (command and settings), ``log.csv`` and ``model.{safetensors,json}``
(the exported actor, ``planners.ppo.export``).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import shlex
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from sb3_contrib import MaskablePPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv

from planners.dqn.config import check_macro_switch
from planners.dqn.encoding import TARGETS_VERSION
from planners.dqn.encodings import TARGET_ENCODINGS
from planners.dqn.target_env import TargetEnv
from planners.ppo.export import export_model
from simulator import atomic


@dataclass
class PPOSpec:
    steps: int = 100_000  # env steps (macros) over all envs
    seed: int = 0
    envs: int = 4
    window_s: float = 4 * 3600.0
    end_window_p: float = 0.5
    reward: str = "efficiency"
    energy_price: float = 0.01
    drop_penalty: float = 3.0
    world_episodes: int = 3
    hover: bool | None = None  # None: drawn per world
    gamma: float = 0.99  # per macro (see the module docstring)
    gae_lambda: float = 0.95
    n_steps: int = 256  # per env per rollout
    batch: int = 256
    epochs: int = 10
    lr: float = 3e-4
    ent_coef: float = 0.01
    clip: float = 0.2
    hidden: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    encoding: str = TARGETS_VERSION  # the target encoding (planners.dqn.encodings)
    price_share: float = 0.5  # the relative reward's price, a share of lookahead's foreseen bits/J
    macro_switch: float | None = None  # the macros' switch (RunSpec.macro_switch); None: never

    def to_json(self) -> dict:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        return d


class EpisodePlan:
    """Episode seeds and world keys from one generator, drawn as ``Trainer._episode_plan`` draws them."""

    def __init__(self, seed: int, world_episodes: int):
        self.rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(3)[2])
        self.world_episodes = world_episodes

    def next(self, env: MaskedEnv) -> tuple[int, dict]:
        seed = int(self.rng.integers(2**31))
        if env.world is None or env.world_uses >= self.world_episodes:
            env.world, env.world_uses = int(self.rng.integers(2**31)), 0
        env.world_uses += 1
        return seed, {"world": env.world}


class MaskedEnv(gym.Wrapper):
    """TargetEnv with ``action_masks()`` and the trainer's episode plan (seeds passed to reset are
    ignored: the plan is the run's seed); keeps per-episode returns and slots per macro."""

    def __init__(self, env: TargetEnv, plan: EpisodePlan, stats: dict):
        super().__init__(env)
        self.plan, self.stats = plan, stats
        self.world: int | None = None
        self.world_uses = 0
        self._ret = 0.0

    def reset(self, *, seed=None, options=None):
        seed, options = self.plan.next(self)
        self._ret = 0.0
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._ret += reward
        self.stats["macros"] += 1
        self.stats["slots"] += float(info["elapsed_slots"])
        if terminated or truncated:
            self.stats["returns"].append(self._ret)
        return obs, reward, terminated, truncated, info

    def action_masks(self) -> np.ndarray:
        return np.asarray(self.env.unwrapped.mask, dtype=bool)


def make_vec_env(spec: PPOSpec, stats: dict) -> DummyVecEnv:
    plan = EpisodePlan(spec.seed, spec.world_episodes)

    def one():
        env = TargetEnv(None, window_s=spec.window_s, end_window_p=spec.end_window_p, reward=spec.reward,
                        energy_price=spec.energy_price, drop_penalty=spec.drop_penalty,
                        world_episodes=spec.world_episodes, hover=spec.hover, encoding=spec.encoding,
                        price_share=spec.price_share, macro_switch=spec.macro_switch)
        return MaskedEnv(env, plan, stats)

    return DummyVecEnv([one for _ in range(spec.envs)])


def new_stats() -> dict:
    return {"macros": 0, "slots": 0.0, "returns": []}


class LogCallback(BaseCallback):
    """One log row per rollout: steps, steps/s, mean return of the last 20 episodes, slots per macro."""

    COLUMNS = ("step", "episodes", "sps", "train_return", "slots_per_macro", "entropy_loss", "value_loss")

    def __init__(self, stats: dict, out: Path | None, echo=None):
        super().__init__()
        self.stats, self.out, self.echo, self.rows, self.t0 = stats, out, echo, [], time.perf_counter()

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        s, vals = self.stats, self.model.logger.name_to_value
        row = {"step": self.num_timesteps, "episodes": len(s["returns"]),
               "sps": self.num_timesteps / max(time.perf_counter() - self.t0, 1e-9),
               "train_return": float(np.mean(s["returns"][-20:])) if s["returns"] else float("nan"),
               "slots_per_macro": s["slots"] / max(s["macros"], 1),
               "entropy_loss": vals.get("train/entropy_loss", float("nan")),
               "value_loss": vals.get("train/value_loss", float("nan"))}
        self.rows.append(row)
        if self.echo is not None:
            self.echo(row)
        if self.out is not None:
            buf = io.StringIO()
            w = csv.DictWriter(buf, fieldnames=self.COLUMNS, lineterminator="\n")
            w.writeheader()
            for r in self.rows:
                w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
            atomic.write_text(self.out / "log.csv", buf.getvalue())


def build(spec: PPOSpec, stats: dict) -> MaskablePPO:
    torch.set_num_threads(1)
    act = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[spec.activation]
    return MaskablePPO(
        "MlpPolicy", make_vec_env(spec, stats), learning_rate=spec.lr, n_steps=spec.n_steps,
        batch_size=spec.batch, n_epochs=spec.epochs, gamma=spec.gamma, gae_lambda=spec.gae_lambda,
        clip_range=spec.clip, ent_coef=spec.ent_coef, seed=spec.seed, device="cpu", verbose=0,
        policy_kwargs={"net_arch": {"pi": list(spec.hidden), "vf": list(spec.hidden)}, "activation_fn": act},
    )


def train(spec: PPOSpec, out: Path | None, command: list[str], echo=None) -> MaskablePPO:
    """Train for ``spec.steps`` env steps; with ``out``, write the zip, run.json, log.csv and model.*."""
    stats = new_stats()
    model = build(spec, stats)
    callback = LogCallback(stats, out, echo)
    t0 = time.perf_counter()
    model.learn(total_timesteps=spec.steps, callback=callback, progress_bar=False)
    wall = time.perf_counter() - t0
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        model.save(str(out / "ppo.zip"))
        run = {"command": command, "spec": spec.to_json(), "wall_s": round(wall, 1),
               "slots_per_macro": stats["slots"] / max(stats["macros"], 1)}
        atomic.write_text(out / "run.json", json.dumps(run, indent=2) + "\n")
        export_model(model, out / "model", command, {"run": spec.to_json()}, spec.encoding)
    model.wall_s = wall
    model.slots_per_macro = stats["slots"] / max(stats["macros"], 1)
    return model


def main(argv: list[str] | None = None) -> int:
    d = PPOSpec()
    ap = argparse.ArgumentParser(prog="python -m planners.ppo.train", description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    for name in ("steps", "seed", "envs", "n_steps", "batch", "epochs", "world_episodes"):
        ap.add_argument("--" + name.replace("_", "-"), type=int, default=getattr(d, name))
    for name in ("window_s", "end_window_p", "energy_price", "drop_penalty", "gamma", "gae_lambda", "lr",
                 "ent_coef", "clip", "price_share"):
        ap.add_argument("--" + name.replace("_", "-"), type=float, default=getattr(d, name))
    ap.add_argument("--hidden", default=",".join(map(str, d.hidden)))
    ap.add_argument("--activation", default=d.activation, choices=["tanh", "relu"])
    ap.add_argument("--hover", default="random", choices=["random", "always", "never"])
    ap.add_argument("--encoding", default=d.encoding, choices=sorted(TARGET_ENCODINGS))
    ap.add_argument("--reward", default=d.reward, choices=["efficiency", "relative"])
    ap.add_argument("--macro-switch", type=float, default=d.macro_switch,
                    help="end a relay macro on its way once lookahead values it below (1 - this) of its best plan, in (0, 1)")
    args = ap.parse_args(argv)
    try:
        check_macro_switch(args.macro_switch)
    except ValueError:
        print(f"error: --macro-switch: must be in (0, 1), got {args.macro_switch}", file=sys.stderr)
        return 2
    if (args.out / "ppo.zip").exists():
        print(f"error: --out {args.out}: already holds a run", file=sys.stderr)
        return 2
    kw = {k: v for k, v in vars(args).items() if k not in ("out", "hidden", "hover")}
    spec = PPOSpec(**kw, hidden=tuple(int(h) for h in args.hidden.split(",")),
                   hover={"random": None, "always": True, "never": False}[args.hover])
    command = ["python", "-m", "planners.ppo.train", *(sys.argv[1:] if argv is None else argv)]
    args.out.mkdir(parents=True, exist_ok=True)
    echo = lambda r: print(f"step {r['step']:>8}  {r['sps']:6.0f} steps/s  return {r['train_return']:9.3f}  "  # noqa: E731
                           f"slots/macro {r['slots_per_macro']:.1f}", file=sys.stderr, flush=True)
    model = train(spec, args.out, command, echo)
    print(f"wrote {args.out / 'ppo.zip'}, {args.out / 'model.safetensors'} ({model.wall_s:.0f} s); "
          f"command: {shlex.join(command)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
