"""Training loop (the paper's Algorithm 1 with the additions of docs/dqn.md), resumable exactly.

Several envs are stepped together: one batched forward pass picks all their actions. Transitions
go through an n-step accumulator into the replay memory; every ``train_every`` env steps one
minibatch of G (with the newest transition, CER) updates theta; theta' is copied every U updates.
epsilon decays per finished episode and drops to 0 below eps_expt.

Exact resume: a checkpoint holds the networks, Adam, the replay memory, every random generator,
and for each env the seed and options of its current episode plus the actions taken so far; the
env is rebuilt by replaying those actions through the (deterministic) simulator. So a run killed
and resumed produces the same curve as one that was never interrupted.
"""

from __future__ import annotations

import csv
import io
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from planners.dqn import checkpoint as ck
from planners.dqn.agent import DQNAgent, DQNConfig, epsilon
from planners.dqn.replay import ReplayMemory
from simulator import atomic
from simulator.metrics import episode_metrics

LOG_COLUMNS = ("step", "episodes", "updates", "epsilon", "loss", "train_return",
               "eval_return", "eval_bits_per_joule", "eval_collection_ratio", "eval_depletions")


@dataclass
class RunSpec:
    kind: str = "targets"  # "moves" (four-move DQN) or "targets" (target-picking variant)
    scenarios: list[str] = field(default_factory=list)  # training worlds, unless random_worlds
    random_worlds: bool = True
    window_s: float | None = 4 * 3600.0
    end_window_p: float = 0.3  # share of training windows ending at the horizon (where leftovers cost)
    reward: str = "efficiency"
    energy_price: float = 0.01  # per move-slot of energy, in buffer-fulls of data
    drop_penalty: float = 1.0  # per buffer-full of dropped data
    slot_gamma: float = 0.999  # per-slot discount of the target env
    steps: int = 100_000
    seed: int = 0
    eval_every: int = 10_000
    eval_scenarios: list[str] = field(default_factory=list)
    eval_seeds: list[int] = field(default_factory=lambda: [101, 102])
    eval_window_s: float | None = None  # None: whole horizon
    checkpoint_every: int = 10_000
    world_episodes: int = 3

    def to_json(self) -> dict:
        return dict(self.__dict__)

    @classmethod
    def from_json(cls, d: dict) -> RunSpec:
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"run spec: unknown field(s) {sorted(unknown)}")
        return cls(**d)


def make_env(spec: RunSpec, scenario=None, window_s: float | None = None, world_episodes=None):
    """An env for this run; ``window_s`` None runs whole horizons (evaluation)."""
    kwargs = dict(window_s=window_s, reward=spec.reward, energy_price=spec.energy_price, end_window_p=spec.end_window_p,
                  drop_penalty=spec.drop_penalty)
    if spec.kind == "targets":
        from planners.dqn.target_env import TargetEnv

        return TargetEnv(scenario, gamma=spec.slot_gamma, world_episodes=world_episodes or spec.world_episodes, **kwargs)
    from planners.dqn.env import CollectorSimEnv

    return CollectorSimEnv(scenario, world_episodes=world_episodes or spec.world_episodes, **kwargs)


class EnvSlot:
    """One training env with its current episode's record (for exact replay) and n-step queue."""

    def __init__(self, env, n_step: int):
        self.env = env
        self.queue: deque = deque()
        self.n_step = n_step
        self.seed = 0
        self.options: dict = {}
        self.actions: list[int] = []
        self.ret = 0.0
        self.features = None
        self.mask = None
        self.world: int | None = None
        self.world_uses = 0

    def start(self, seed: int, options: dict) -> None:
        self.seed, self.options, self.actions, self.ret = seed, options, [], 0.0
        self.queue.clear()
        self.features, info = self.env.reset(seed=seed, options=options)
        self.mask = info["action_mask"].astype(bool)


class Trainer:
    def __init__(self, spec: RunSpec, cfg: DQNConfig, out: Path, command: list[str],
                 on_progress: Callable[[dict], None] | None = None):
        self.spec, self.cfg, self.out, self.command = spec, cfg, out, command
        out.mkdir(parents=True, exist_ok=True)
        self.on_progress = on_progress
        probe = make_env(spec, self._train_scenario(0), window_s=spec.window_s)
        self.obs_dim, self.n_actions = probe.observation_space.shape[0], probe.action_space.n
        self.agent = DQNAgent(cfg, self.obs_dim, self.n_actions, seed=spec.seed)
        root = np.random.SeedSequence(spec.seed)
        act_ss, replay_ss, env_ss = root.spawn(3)
        self.rng = np.random.default_rng(act_ss)  # exploration
        self.env_rng = np.random.default_rng(env_ss)  # episode seeds and worlds
        self.memory = ReplayMemory(cfg.memory, self.obs_dim, self.n_actions, np.random.default_rng(replay_ss))
        self.slots = [EnvSlot(make_env(spec, self._train_scenario(i), window_s=spec.window_s), cfg.n_step)
                      for i in range(cfg.envs)]
        self.step = 0
        self.episodes = 0
        self.last_loss = float("nan")
        self.recent_returns: deque = deque(maxlen=20)
        self.log_rows: list[dict] = []
        self.eval_envs: dict = {}
        self.best_score: float | None = None  # best greedy-evaluation return so far ("best" model)

    # --- worlds ----------------------------------------------------------------------------------

    def _train_scenario(self, i: int):
        if self.spec.random_worlds or not self.spec.scenarios:
            return None
        from simulator.scenario import load_scenario

        return load_scenario(self.spec.scenarios[i % len(self.spec.scenarios)])

    def _episode_plan(self, s: EnvSlot) -> tuple[int, dict]:
        seed = int(self.env_rng.integers(2**31))
        if not (self.spec.random_worlds or not self.spec.scenarios):
            return seed, {}
        if s.world is None or s.world_uses >= self.spec.world_episodes:
            s.world, s.world_uses = int(self.env_rng.integers(2**31)), 0
        s.world_uses += 1
        return seed, {"world": s.world}

    # --- the loop --------------------------------------------------------------------------------

    def _start_all(self) -> None:
        for s in self.slots:
            s.start(*self._episode_plan(s))

    def _push(self, s: EnvSlot, terminal_or_end: bool, done_terminal: bool) -> None:
        """Move finished n-step transitions from the env's queue into the memory."""
        while s.queue and (len(s.queue) >= s.n_step or terminal_or_end):
            ret, disc = 0.0, 1.0
            for (_, _, r, g) in s.queue:
                ret += disc * r
                disc *= g
            obs, action = s.queue[0][0], s.queue[0][1]
            discount = 0.0 if done_terminal else disc
            self.memory.add(obs, action, ret, discount, s.features, s.mask)
            s.queue.popleft()

    def _env_step(self, s: EnvSlot, action: int) -> None:
        prev = s.features
        features, reward, terminated, truncated, info = s.env.step(action)
        s.actions.append(int(action))
        s.ret += reward
        if "slots" in info:  # macro step: discounted within, gamma^slots to the bootstrap
            r, g = info["discounted_reward"], self.spec.slot_gamma ** info["slots"]
        else:
            r, g = reward, self.cfg.gamma
        s.queue.append((prev, int(action), r, g))
        s.features, s.mask = features, info["action_mask"].astype(bool)
        ended = terminated or truncated
        self._push(s, ended, terminated)
        if ended:
            self.episodes += 1
            self.recent_returns.append(s.ret)
            s.start(*self._episode_plan(s))

    def _learn(self) -> None:
        cfg = self.cfg
        if len(self.memory) < max(cfg.learning_starts, cfg.batch):
            return
        m = self.memory
        idx = m.sample_indices(cfg.batch)
        self.last_loss = self.agent.update_from(m, idx)

    def run(self) -> None:
        spec, cfg = self.spec, self.cfg
        if self.step == 0:
            self._start_all()
        t0, s0 = time.perf_counter(), self.step
        while self.step < spec.steps:
            eps = epsilon(cfg, self.episodes)
            feats = np.stack([s.features for s in self.slots])
            masks = np.stack([s.mask for s in self.slots])
            actions = self.agent.act(feats, masks, eps, self.rng)
            for s, a in zip(self.slots, actions):
                self._env_step(s, int(a))
                self.step += 1
                if self.step % cfg.train_every == 0:
                    self._learn()
                if self.step % spec.eval_every == 0 or self.step == spec.steps:
                    self._log(eps, evaluate=True)
                if self.step % spec.checkpoint_every == 0 or self.step == spec.steps:
                    self.save_checkpoint()
                if self.step >= spec.steps:
                    break
            if self.on_progress is not None:
                dt = time.perf_counter() - t0
                self.on_progress({"step": self.step, "sps": (self.step - s0) / dt if dt > 0 else 0.0,
                                  "epsilon": eps, "loss": self.last_loss, "return": self.train_return(),
                                  "episodes": self.episodes})
        self._write_log(plot=True)
        self.export_model(self.out / "model")

    def train_return(self) -> float:
        return float(np.mean(self.recent_returns)) if self.recent_returns else float("nan")

    # --- evaluation ------------------------------------------------------------------------------

    def evaluate(self) -> dict:
        """Greedy policy (epsilon 0) on the evaluation scenarios and fixed seeds."""
        rows = []
        for path in self.spec.eval_scenarios:
            env = self.eval_envs.get(path)
            if env is None:
                env = self.eval_envs[path] = make_env(self.spec, path, window_s=self.spec.eval_window_s)
            for seed in self.spec.eval_seeds:
                rows.append(run_greedy_episode(self.agent, env, seed))
        if not rows:
            return {}
        return {
            "eval_return": float(np.mean([r["return"] for r in rows])),
            "eval_bits_per_joule": float(np.mean([r["bits_per_joule"] for r in rows])),
            "eval_collection_ratio": float(np.mean([r["collection_ratio"] for r in rows])),
            "eval_depletions": int(sum(r["depleted"] for r in rows)),
        }

    def _log(self, eps: float, evaluate: bool) -> None:
        row = {"step": self.step, "episodes": self.episodes, "updates": self.agent.updates, "epsilon": eps,
               "loss": self.last_loss, "train_return": self.train_return()}
        if evaluate:
            row.update(self.evaluate())
            score = row.get("eval_return")
            if score is not None and (self.best_score is None or score > self.best_score):
                self.best_score = score
                self.export_model(self.out / "best")
        self.log_rows.append(row)
        self._write_log(plot=False)

    def _write_log(self, plot: bool = True) -> None:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=LOG_COLUMNS, lineterminator="\n", restval="")
        w.writeheader()
        for row in self.log_rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
        atomic.write_text(self.out / "log.csv", buf.getvalue())
        if plot:
            from planners.dqn.plots import plot_learning_curve

            plot_learning_curve(self.log_rows, self.out / "learning_curve.png")

    # --- files -----------------------------------------------------------------------------------

    def model_meta(self) -> dict:
        return ck.model_meta(self.spec.kind, self.cfg.to_json(), self.command,
                             {"run": self.spec.to_json(), "step": self.step})

    def export_model(self, stem: Path) -> None:
        ck.write_model(self.agent.policy, self.model_meta(), stem)

    def save_checkpoint(self) -> Path:
        a = self.agent
        opt = a.optimizer.state_dict()
        opt_tensors = {f"{i}.{k}": v for i, st in opt["state"].items() for k, v in st.items()}
        envs = [{"seed": s.seed, "options": s.options, "actions": s.actions, "ret": s.ret, "world": s.world,
                 "world_uses": s.world_uses} for s in self.slots]
        queues = {}
        for i, s in enumerate(self.slots):
            for j, (o, act, r, g) in enumerate(s.queue):
                queues[f"q{i}.{j}.obs"] = np.asarray(o, dtype=np.float32)
                queues[f"q{i}.{j}.arg"] = np.array([act, r, g], dtype=np.float64)
        meta = self.model_meta()
        meta.update(
            step=self.step, episodes=self.episodes, updates=a.updates, last_loss=self.last_loss,
            recent_returns=list(self.recent_returns), log_rows=self.log_rows, envs=envs, best_score=self.best_score,
            queue_lengths=[len(s.queue) for s in self.slots],
            rng={"act": self.rng.bit_generator.state, "env": self.env_rng.bit_generator.state,
                 "replay": self.memory.rng.bit_generator.state},
            optimizer_groups=opt["param_groups"],
        )
        files = {
            "policy.safetensors": {"type": "torch", "data": a.policy.state_dict()},
            "target.safetensors": {"type": "torch", "data": a.target.state_dict()},
            "optimizer.safetensors": {"type": "torch", "data": opt_tensors or {"empty": torch.zeros(1)}},
            "replay.safetensors": {"type": "numpy", "data": self.memory.state()},
            "queues.safetensors": {"type": "numpy", "data": queues or {"empty": np.zeros(1)}},
        }
        return ck.write_checkpoint(self.out, self.step, files, meta)

    @classmethod
    def resume(cls, out: Path, on_progress=None, steps: int | None = None) -> Trainer:
        folder = ck.latest_checkpoint(out)
        meta = ck.read_checkpoint_meta(folder)
        try:
            spec = RunSpec.from_json(meta["run"])
            cfg = DQNConfig.from_json(meta["config"])
        except (KeyError, TypeError, ValueError) as e:
            raise ck.CheckpointError(f"{folder / 'checkpoint.json'}: bad run settings ({e})") from None
        if steps is not None:
            spec.steps = steps
        t = cls(spec, cfg, out, meta.get("command", []), on_progress)
        try:
            t._restore(folder, meta)
        except (KeyError, TypeError, ValueError, IndexError) as e:
            if isinstance(e, ck.CheckpointError):
                raise
            raise ck.CheckpointError(f"{folder}: inconsistent checkpoint ({e})") from None
        return t

    def _restore(self, folder: Path, meta: dict) -> None:
        a = self.agent
        ck.load_state_dict(a.policy, ck.read_tensors(folder / "policy.safetensors"), folder / "policy.safetensors")
        ck.load_state_dict(a.target, ck.read_tensors(folder / "target.safetensors"), folder / "target.safetensors")
        opt_t = ck.read_tensors(folder / "optimizer.safetensors")
        state: dict = {}
        for key, v in opt_t.items():
            if key == "empty":
                continue
            i, name = key.split(".", 1)
            state.setdefault(int(i), {})[name] = v
        a.optimizer.load_state_dict({"state": state, "param_groups": meta["optimizer_groups"]})
        self.memory.load_state(ck.read_arrays(folder / "replay.safetensors"))
        self.rng.bit_generator.state = meta["rng"]["act"]
        self.env_rng.bit_generator.state = meta["rng"]["env"]
        self.memory.rng.bit_generator.state = meta["rng"]["replay"]
        a.updates = int(meta["updates"])
        self.step, self.episodes = int(meta["step"]), int(meta["episodes"])
        self.last_loss = float(meta["last_loss"])
        self.best_score = meta.get("best_score")
        self.recent_returns.extend(meta["recent_returns"])
        self.log_rows = [dict(r) for r in meta["log_rows"]]
        queues = ck.read_arrays(folder / "queues.safetensors")
        if len(meta["envs"]) != len(self.slots):
            raise ck.CheckpointError(f"{folder}: {len(meta['envs'])} envs recorded, config has {len(self.slots)}")
        for i, (s, rec) in enumerate(zip(self.slots, meta["envs"])):
            s.start(int(rec["seed"]), rec["options"])
            for act in rec["actions"]:  # the simulator is deterministic: replaying rebuilds the state
                features, _, _, _, info = s.env.step(int(act))
                s.features, s.mask = features, info["action_mask"].astype(bool)
            s.actions, s.ret = list(rec["actions"]), float(rec["ret"])
            s.world, s.world_uses = rec["world"], int(rec["world_uses"])
            for j in range(meta["queue_lengths"][i]):
                act, r, g = queues[f"q{i}.{j}.arg"]
                s.queue.append((queues[f"q{i}.{j}.obs"], int(act), float(r), float(g)))
        self._write_log(plot=False)


def run_greedy_episode(agent: DQNAgent, env, seed: int) -> dict:
    features, info = env.reset(seed=seed, options={"world_seed": seed} if env.scenario is not None else {"world": seed})
    total = 0.0
    while True:
        a = int(agent.greedy(features[None], info["action_mask"].astype(bool)[None])[0])
        features, r, term, trunc, info = env.step(a)
        total += r
        if term or trunc:
            break
    m = episode_metrics(env.sim)
    return {"return": total, "bits_per_joule": m["bits_per_joule"], "collection_ratio": m["collection_ratio"],
            "depleted": m["depleted"]}
