"""Training loop (the paper's Algorithm 1 with the additions of docs/dqn.md), resumable exactly.

Several envs are stepped together: one batched forward pass picks all their actions. Transitions
go through an n-step accumulator into the replay memory; every ``train_every`` env steps one
minibatch of G (with the newest transition, CER) updates theta; theta' is copied every U updates.
epsilon decays per finished episode and drops to 0 below eps_expt. The actions not drawn at random
are the greedy ones, or lookahead's (``behaviour="expert"``).

Exact resume (``planners.dqn.checkpoint.save_run`` / ``restore_run``): a checkpoint holds the
networks, Adam, the replay memory, every random generator, and for each env the seed and options
of its current episode plus the actions taken so far; the env is rebuilt by replaying those
actions through the (deterministic) simulator. So a run killed and resumed produces the same curve
as one that was never interrupted.
"""

from __future__ import annotations

import csv
import io
import time
from collections import deque
from pathlib import Path
from typing import Callable

import numpy as np

from planners.dqn import checkpoint as ck
from planners.dqn.agent import DQNAgent, epsilon
from planners.dqn.config import DQNConfig, RunSpec
from planners.dqn.encoding import MOVES_VERSION, TARGETS_VERSION
from planners.dqn.replay import ReplayMemory
from simulator import atomic
from simulator.metrics import episode_metrics

LOG_COLUMNS = ("step", "episodes", "updates", "epsilon", "loss", "train_return",
               "eval_return", "eval_bits_per_joule", "eval_collection_ratio", "eval_depletions")


def make_env(spec: RunSpec, scenario=None, window_s: float | None = None, world_episodes=None, expert: bool = False):
    """An env for this run; ``window_s`` None runs whole horizons (evaluation); ``expert``: label
    every state with lookahead's action (for the margin loss)."""
    kwargs = dict(window_s=window_s, reward=spec.reward, energy_price=spec.energy_price, end_window_p=spec.end_window_p,
                  drop_penalty=spec.drop_penalty, hover=spec.hover, expert=expert)
    if spec.kind == "targets":
        from planners.dqn.target_env import TargetEnv

        return TargetEnv(scenario, gamma=spec.slot_gamma, world_episodes=world_episodes or spec.world_episodes,
                         encoding=spec.encoding or TARGETS_VERSION, price_share=spec.price_share,
                         macro_switch=spec.macro_switch, **kwargs)
    if spec.kind == "map-moves":
        from planners.dqn.map_env import MapMovesEnv

        if expert:
            raise ValueError("expert_margin: the map DQN's env has no expert labels")
        return MapMovesEnv(scenario, world_episodes=world_episodes or spec.world_episodes, **kwargs)
    from planners.dqn.env import CollectorSimEnv

    return CollectorSimEnv(scenario, world_episodes=world_episodes or spec.world_episodes,
                           encoding=spec.encoding or MOVES_VERSION, **kwargs)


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
        self.expert = -1  # the expert's action in the current state (-1: none)
        self.world: int | None = None
        self.world_uses = 0

    def start(self, seed: int, options: dict) -> None:
        self.seed, self.options, self.actions, self.ret = seed, options, [], 0.0
        self.queue.clear()
        self.features, info = self.env.reset(seed=seed, options=options)
        self.mask = info["action_mask"].astype(bool)
        self.expert = int(info.get("expert_action", -1))

    def record(self) -> dict:
        """What a checkpoint keeps of this env (the n-step queue is stored beside it)."""
        return {"seed": self.seed, "options": self.options, "actions": self.actions, "ret": self.ret,
                "world": self.world, "world_uses": self.world_uses}

    def restore(self, rec: dict, queue: list) -> None:
        """Rebuild the env from ``record()``: the simulator is deterministic, so replaying the
        episode's actions from its seed and options gives back its state."""
        self.start(int(rec["seed"]), rec["options"])
        for act in rec["actions"]:
            self.features, _, _, _, info = self.env.step(int(act))
            self.mask = info["action_mask"].astype(bool)
            self.expert = int(info.get("expert_action", -1))
        self.actions, self.ret = list(rec["actions"]), float(rec["ret"])
        self.world, self.world_uses = rec["world"], int(rec["world_uses"])
        self.queue.extend(queue)


class Trainer:
    def __init__(self, spec: RunSpec, cfg: DQNConfig, out: Path, command: list[str],
                 on_progress: Callable[[dict], None] | None = None):
        self.spec, self.cfg, self.out, self.command = spec, cfg, out, command
        out.mkdir(parents=True, exist_ok=True)
        self.on_progress = on_progress
        labels = cfg.labelled
        probe = make_env(spec, self._train_scenario(0), window_s=spec.window_s, expert=labels)
        self.obs_dim, self.n_actions = probe.observation_space.shape[0], probe.action_space.n
        self.agent = DQNAgent(cfg, self.obs_dim, self.n_actions, seed=spec.seed, kind=spec.kind)
        root = np.random.SeedSequence(spec.seed)
        act_ss, replay_ss, env_ss = root.spawn(3)
        self.rng = np.random.default_rng(act_ss)  # exploration
        self.env_rng = np.random.default_rng(env_ss)  # episode seeds and worlds
        self.memory = ReplayMemory(cfg.memory, self.obs_dim, self.n_actions, np.random.default_rng(replay_ss))
        self.slots = [EnvSlot(make_env(spec, self._train_scenario(i), window_s=spec.window_s, expert=labels), cfg.n_step)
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
            for (_, _, r, g, _) in s.queue:
                ret += disc * r
                disc *= g
            obs, action, _, _, expert = s.queue[0]
            discount = 0.0 if done_terminal else disc
            self.memory.add(obs, action, ret, discount, s.features, s.mask, expert, s.expert)
            s.queue.popleft()

    def _env_step(self, s: EnvSlot, action: int) -> None:
        prev, prev_expert = s.features, s.expert
        features, reward, terminated, truncated, info = s.env.step(action)
        s.actions.append(int(action))
        s.ret += reward
        # SMDP: the next state is discounted by the simulated time the step took (recharges included)
        if "discounted_reward" in info:  # macro step: discounted within, per-slot gamma
            r, g = info["discounted_reward"], self.spec.slot_gamma ** info["elapsed_slots"]
        else:
            r, g = reward, self.cfg.gamma ** info["elapsed_slots"]
        s.queue.append((prev, int(action), r, g, prev_expert))
        s.features, s.mask = features, info["action_mask"].astype(bool)
        s.expert = int(info.get("expert_action", -1))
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
            experts = np.array([s.expert for s in self.slots]) if cfg.labelled else None
            base = experts if cfg.behaviour == "expert" else None
            actions = self.agent.act(feats, masks, eps, self.rng, base, experts if cfg.deviate_margin is not None else None)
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

    def _eval_worlds(self) -> list:
        """The evaluation scenario files, then the first ``eval_worlds`` worlds of ``eval_family``."""
        worlds: list = list(self.spec.eval_scenarios)
        if self.spec.eval_worlds:
            from planners.dqn.worlds import world_family

            worlds += world_family(self.spec.eval_family, self.spec.eval_worlds)
        return worlds

    def evaluate(self) -> dict:
        """Greedy policy (epsilon 0) on the evaluation scenarios (and family worlds) and fixed seeds."""
        rows = []
        for world in self._eval_worlds():
            key = world if isinstance(world, str) else world.name
            env = self.eval_envs.get(key)
            if env is None:
                env = self.eval_envs[key] = make_env(self.spec, world, window_s=self.spec.eval_window_s)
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
            self.export_model(self.out / f"model-{self.step:09d}")  # a snapshot to select among afterwards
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
                             {"run": self.spec.to_json(), "step": self.step}, encoding=self.spec.encoding or None)

    def export_model(self, stem: Path) -> None:
        ck.write_model(self.agent.policy, self.model_meta(), stem)

    def save_checkpoint(self) -> Path:
        return ck.save_run(self)

    @classmethod
    def resume(cls, out: Path, on_progress=None, steps: int | None = None) -> Trainer:
        """The run in ``out`` as its last checkpoint left it; ``steps`` replaces its total if given."""
        folder, meta = ck.read_run(out)
        try:
            spec = RunSpec.from_json(meta["run"])
            cfg = DQNConfig.from_json(meta["config"])
        except (KeyError, TypeError, ValueError) as e:
            raise ck.CheckpointError(f"{folder / 'checkpoint.json'}: bad run settings ({e})") from None
        if steps is not None:
            spec.steps = steps
        try:  # settings a hand edit broke (a negative window or width) fail here, not later
            t = cls(spec, cfg, out, meta.get("command", []), on_progress)
        except (TypeError, ValueError, RuntimeError) as e:
            raise ck.CheckpointError(f"{folder / 'checkpoint.json'}: bad run settings ({e})") from None
        ck.restore_run(t, folder, meta)
        t._write_log(plot=False)
        return t


def run_greedy_episode(agent: DQNAgent, env, seed: int) -> dict:
    features, info = env.reset(seed=seed, options={"world_seed": seed} if env.scenario is not None else {"world": seed})
    total = 0.0
    expert_of = env.encoding_expert if agent.cfg.deviate_margin is not None else None
    while True:
        expert = None if expert_of is None else expert_of(features[None])
        a = int(agent.greedy(features[None], info["action_mask"].astype(bool)[None], expert)[0])
        features, r, term, trunc, info = env.step(a)
        total += r
        if term or trunc:
            break
    m = episode_metrics(env.sim)
    return {"return": total, "bits_per_joule": m["bits_per_joule"], "collection_ratio": m["collection_ratio"],
            "depleted": m["depleted"]}
