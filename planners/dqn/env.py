"""Gymnasium environment over the SimPy model (``Simulation.begin``/``step``), not a copy of it.

``CollectorSimEnv`` offers the paper's moves (north, east, south, west, hover) as ``Discrete(5)``;
the observation is the shared, K- and grid-independent encoding of ``planners.dqn.encoding``, and
``info["action_mask"]`` marks the moves that stay on the grid, are allowed by the scenario and leave
a safe spot reachable with the energy left.

The world is chosen at ``reset(seed, options)``: ``options["scenario"]`` (a path or a Scenario),
else the env's own scenario, else a random training world. With ``window_s`` an episode covers a
window of the horizon starting at a random time (the node starts charged at its start cell) and
ends ``truncated`` when the window closes; a window that would close less than a slot before the
horizon runs to the horizon (up to a slot longer) and ends ``terminated``. Without ``window_s`` the
whole horizon is run (evaluation).

``encoding`` names the observation encoding (``planners.dqn.encodings``: ``moves-v1``, or
``moves-plans-v1`` with lookahead's move and target in it).

Rewards: ``"paper"`` (default) is the scenario's threshold reward, exactly as the model books it.
``"efficiency"`` is an alternative for learning: collected data in buffer-fulls, minus a price per
move-slot of energy, minus dropped data (times ``drop_penalty``), minus data left in the buffers when the horizon ends,
plus the scenario's depletion penalty; see docs/dqn.md for why.

With ``expert=True``, ``info["expert_action"]`` (at reset and every step) is lookahead's action in
the new state (``planners.lookahead``; -1 where its move is masked), the label of DQfD's margin
loss (docs/dqn.md, "Learning from lookahead").

``info["elapsed_slots"]`` is the simulated time a step took, in slots: 1 for a slot flown, more
when the slot ended in a recharge (which takes simulated time inside the same step). A learner
discounts the next state by ``gamma ** elapsed_slots`` (an SMDP), so recharging is not free.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np

from planners.dqn.config import RunSpec
from planners.dqn.encoding import MOVES_VERSION, N_MOVES
from planners.dqn.encodings import Encoding, move_encoding
from planners.dqn.worlds import random_world
from simulator.model import Simulation
from simulator.moves import MOVE_ORDER, Move
from simulator.observation import Observation
from simulator.scenario import Scenario, load_scenario
from simulator.traffic import build_traffic

ENV_ID = "collector_sim/CollectorSim-v0"
TARGET_ENV_ID = "collector_sim/CollectorSimTargets-v0"
REWARDS = ("paper", "efficiency", "relative")  # "relative": the target env only (planners.dqn.target_env)
_RUN = RunSpec()  # the reward and window defaults are the training run's (planners/dqn/config.py)


def as_scenario(value: Scenario | str | Path) -> Scenario:
    if isinstance(value, Scenario):
        return value
    if isinstance(value, (str, Path)):
        return load_scenario(value)
    raise TypeError(f"scenario: expected a Scenario or a path, got {type(value).__name__}")


class CollectorSimEnv(gym.Env):
    metadata = {"render_modes": []}
    relative_price = False  # the "relative" reward needs lookahead's plans (TargetEnv)

    def __init__(
        self,
        scenario: Scenario | str | Path | None = None,
        *,
        window_s: float | None = None,
        end_window_p: float = _RUN.end_window_p,
        reward: str = "paper",
        energy_price: float = _RUN.energy_price,
        drop_penalty: float = _RUN.drop_penalty,
        world_episodes: int = _RUN.world_episodes,
        world_horizon_s: float = 43200.0,
        hover: bool | None = _RUN.hover,
        expert: bool = False,
        encoding: str = MOVES_VERSION,
    ):
        self._encoding = self._encoding_for(encoding)
        if reward not in REWARDS:
            raise ValueError(f"reward: must be one of {REWARDS}, got {reward!r}")
        if reward == "relative" and not self.relative_price:
            raise ValueError("reward: 'relative' prices energy by lookahead's plans, which only the target env has")
        if window_s is not None and window_s <= 0:
            raise ValueError(f"window_s: must be positive, got {window_s}")
        self.scenario = as_scenario(scenario) if scenario is not None else None
        self.window_s = window_s
        self.end_window_p = end_window_p
        self.reward_mode = reward
        self.energy_price = energy_price
        self.drop_penalty = drop_penalty
        self.world_episodes = world_episodes
        self.world_horizon_s = world_horizon_s
        self.hover = hover
        self.expert = expert
        self._lookahead = None
        # Unbounded: most features lie in [-1, 1] and a few ratios reach 5, but the total fill
        # grows with the relay count (K / 10), so a box of [-5, 5] did not hold past K = 50.
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(self.obs_dim(),), dtype=np.float32)
        self.action_space = gym.spaces.Discrete(self.n_actions())
        self.sim: Simulation | None = None
        self.obs: Observation | None = None
        self._world: tuple[Scenario, object] | None = None
        self._world_uses = 0
        self._world_key: int | None = None

    # --- subclass hooks (the target env changes these) -----------------------------------------

    def _encoding_for(self, version: str) -> Encoding:
        return move_encoding(version)

    @property
    def encoding_version(self) -> str:
        return self._encoding.version

    def obs_dim(self) -> int:
        return self._encoding.dim

    def n_actions(self) -> int:
        return N_MOVES

    def encode(self, obs: Observation) -> tuple[np.ndarray, np.ndarray]:
        return self._encoding.encode(obs)

    def encoding_expert(self, features: np.ndarray) -> np.ndarray | None:
        """Lookahead's action per row of features, where the encoding carries it (else None)."""
        return None if self._encoding.expert is None else self._encoding.expert(features)

    def expert_action(self, obs: Observation, features: np.ndarray, mask: np.ndarray) -> int:
        """Lookahead's action in ``obs`` (-1 if the mask closes it): read back from the features where
        the encoding carries it (``Encoding.expert``), else lookahead's move, decided here."""
        if self._encoding.expert is not None:
            action = int(self._encoding.expert(features[None])[0])
            return action if mask[action] else -1
        if self._lookahead is None:
            from planners.lookahead import LookaheadPlanner

            self._lookahead = LookaheadPlanner()
        action = MOVE_ORDER.index(self._lookahead.decide(obs).move)
        return action if mask[action] else -1

    def _info(self, obs: Observation, features: np.ndarray, mask: np.ndarray) -> dict:
        info = {"action_mask": mask.astype(np.int8)}
        if self.expert:
            info["expert_action"] = self.expert_action(obs, features, mask)
        return info

    # --- world ---------------------------------------------------------------------------------

    def _pick_world(self, options: dict) -> tuple[Scenario, object]:
        """options: "scenario" (path or Scenario) with an optional "world_seed" overriding its seed;
        or "world" (an int) naming a random training world; else the env's scenario with a seed
        drawn from the env's generator; else a random world reused for ``world_episodes`` resets."""
        chosen = options.get("scenario", self.scenario)
        if chosen is not None:
            s = as_scenario(chosen)
            seed = options.get("world_seed")
            s = s.with_seed(int(seed) if seed is not None else int(self.np_random.integers(2**31)))
            return s, build_traffic(s)
        if "world" in options:
            key = int(options["world"])
            if self._world is None or self._world_key != key:
                self._world, self._world_key = self._random_world(np.random.default_rng(key)), key
            return self._world
        if self._world is None or self._world_uses >= self.world_episodes:
            self._world, self._world_key, self._world_uses = self._random_world(self.np_random), None, 0
        self._world_uses += 1
        return self._world

    def _random_world(self, rng: np.random.Generator) -> tuple[Scenario, object]:
        s = random_world(rng, horizon_s=self.world_horizon_s, hover=self.hover)
        return s, build_traffic(s)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        if seed is not None and "world" not in options:  # a seeded reset draws a fresh world from that seed
            self._world, self._world_key = None, None
        s, plan = self._pick_world(options)
        window = options.get("window_s", self.window_s)
        if window:  # at least one slot: a slow robot's slot may outlast a short window
            window = max(float(window), s.slot_s)
        start, stop = 0.0, None
        if "start_s" in options:
            start = float(options["start_s"])
            stop = start + window if window else None
        elif window and window < s.horizon_s:
            latest = s.horizon_s - window
            start = latest if self.np_random.uniform() < self.end_window_p else float(self.np_random.uniform(0, latest))
            start = float(np.floor(start / s.slot_s) * s.slot_s)
            stop = start + window
            if stop + s.slot_s > s.horizon_s:  # no slot fits after it: the window ends at the horizon, where
                stop = s.horizon_s  # leftovers count (the floor above would stop it short, a truncation)
        self.sim = Simulation(s, None, plan=plan, start_s=start, stop_s=stop, record=False)
        self.obs = self.sim.begin()
        self._cap_ref = float(self.sim.bank.capacity_bits.mean())
        self._used = self.sim.energy_used_j
        self._dropped = self.sim.bank.dropped_total_bits
        if self.obs is None:
            raise ValueError(f"scenario {s.name}: the window [{start}, {stop}) holds no decision slot")
        features, mask = self.encode(self.obs)
        self.mask = mask
        return features, self._info(self.obs, features, mask)

    # --- one slot --------------------------------------------------------------------------------

    def _slot(self, move: Move) -> float:
        """Play one slot; return its reward under the env's reward mode."""
        sim = self.sim
        if move not in sim.allowed:
            raise ValueError(f"action {move.value!r} is not allowed in scenario {sim.scenario.name!r}")
        self.obs = sim.step(move)
        if self.reward_mode == "paper":
            return float(sim.last_reward)
        # "efficiency" and "relative" differ only in the price of energy (_energy_cost)
        used, dropped = sim.energy_used_j, sim.bank.dropped_total_bits
        r = sim.last_bits / self._cap_ref
        r -= self._energy_cost(used - self._used)
        r -= self.drop_penalty * (dropped - self._dropped) / self._cap_ref
        self._used, self._dropped = used, dropped
        if sim.depleted:
            r += sim.scenario.reward.r_finish
        elif sim.done and self._at_horizon():
            r -= float(sim.bank.buffered_total_bits) / self._cap_ref
        return r

    def _energy_cost(self, joules: float) -> float:
        """The efficiency reward's price of ``joules``, in buffer-fulls: ``energy_price`` per move-slot."""
        return self.energy_price * joules / self.sim.move_j

    def _at_horizon(self) -> bool:
        return self.sim.stop_s >= self.sim.scenario.horizon_s - 1e-9

    def _outcome(self, reward: float):
        sim = self.sim
        terminated = bool(sim.depleted or (sim.done and self._at_horizon()))
        truncated = bool(sim.done and not terminated)
        obs = self.obs if self.obs is not None else sim.observe()
        features, mask = self.encode(obs)
        self.mask = mask
        info = self._info(obs, features, mask)
        info.update(bits=sim.last_bits, depleted=sim.depleted)
        return features, float(reward), terminated, truncated, info

    def _check_running(self) -> None:
        if self.sim is None:
            raise RuntimeError("call reset() before step()")
        if self.sim.done:
            raise RuntimeError("the episode has ended; call reset()")

    def _elapsed_slots(self, since_s: float) -> float:
        """Simulated time since ``since_s`` in slots, recharging included (the SMDP's duration)."""
        return (self.sim.env.now - since_s) / self.sim.scenario.slot_s

    def step(self, action):
        self._check_running()
        start = self.sim.env.now
        features, reward, terminated, truncated, info = self._outcome(self._slot(MOVE_ORDER[int(action)]))
        info["elapsed_slots"] = self._elapsed_slots(start)
        return features, reward, terminated, truncated, info


def register_envs() -> None:
    """Register both env ids with gymnasium (the one place they are registered; call it before
    ``gym.make``). Idempotent."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="planners.dqn.env:CollectorSimEnv")
    if TARGET_ENV_ID not in gym.registry:
        gym.register(id=TARGET_ENV_ID, entry_point="planners.dqn.target_env:TargetEnv")
