"""The target-picking variant's env: one step = one macro (park, or go collect relay j).

Same world choice, windows and rewards as ``planners.dqn.env.CollectorSimEnv``; the slots of a
macro are played through the same SimPy model one by one. The reward of a step is the sum of its
slots' rewards; ``info["elapsed_slots"]`` (simulated time in slots, recharges included; ``slots``
counts the slots flown) and ``info["discounted_reward"]`` (each slot's reward discounted by the
per-slot ``gamma`` to the power of its start time in slots) let a learner treat macros of
different lengths correctly (an SMDP).

The ``relative`` reward is the efficiency reward with energy priced at ``price_share`` of the
bits per joule lookahead foresees (the mean, over this episode's decisions so far, of its best
plan's score; ``planners.dqn.encoding_plans.foreseen_best``). Maximising bits - price x energy
gives the best bits per joule when the price is that best ratio (Dinkelbach 1967); a fixed price
per move-slot is right for one kind of world only (docs/dqn.md, "Rewards").
"""

from __future__ import annotations

import numpy as np

from planners.dqn.config import check_macro_switch
from planners.dqn.encoding import N_TARGET_ACTIONS, TARGETS_VERSION
from planners.dqn.encoding_plans import PLANS_V2, PLANS_VERSIONS, foreseen_best, plan_features
from planners.dqn.env import TARGET_ENV_ID, CollectorSimEnv
from planners.dqn.macro import Macro, macro_for
from planners.dqn.encodings import Encoding, target_encoding
from simulator.observation import Observation

__all__ = ["TARGET_ENV_ID", "TargetEnv"]


class TargetEnv(CollectorSimEnv):
    """``encoding``: the version of the target encoding the agent reads (planners.dqn.encodings)."""

    relative_price = True

    def __init__(self, *args, gamma: float = 0.999, encoding: str = TARGETS_VERSION, price_share: float = 0.5,
                 macro_switch: float | None = None, **kwargs):
        if not 0 <= price_share <= 10:
            raise ValueError(f"price_share: must be in [0, 10], got {price_share}")
        self.gamma = gamma
        self.price_share = price_share
        self.macro_switch = check_macro_switch(macro_switch)  # Macro.switch_below of every macro it picks
        self._foreseen = [0.0, 0]  # sum and count of the positive best-plan scores this episode
        self.candidates = np.zeros(0, dtype=np.int64)
        super().__init__(*args, encoding=encoding, **kwargs)
        if self.expert and self._encoding.expert is None:  # lookahead's move is no target action
            raise ValueError(f"expert: lookahead's pick is read from a plans encoding {PLANS_VERSIONS}, "
                             f"not {self.encoding_version}")

    def _encoding_for(self, version: str) -> Encoding:
        return target_encoding(version)

    def n_actions(self) -> int:
        return N_TARGET_ACTIONS

    def encode(self, obs: Observation):
        if self._encoding.version in PLANS_VERSIONS:
            features, mask, self.candidates, best = plan_features(obs, self._encoding.version == PLANS_V2)
        else:
            features, mask, self.candidates = self._encoding.encode(obs)
            best = foreseen_best(obs) if self.reward_mode == "relative" else 0.0
        if best > 0:
            self._foreseen[0] += best
            self._foreseen[1] += 1
        return features, mask

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._foreseen = [0.0, 0]
        return super().reset(seed=seed, options=options)

    def _energy_cost(self, joules: float) -> float:
        if self.reward_mode != "relative":
            return super()._energy_cost(joules)
        total, count = self._foreseen
        return self.price_share * (total / count if count else 0.0) * joules / self._cap_ref

    def step(self, action):
        self._check_running()
        macro = macro_for(int(action), self.candidates, self.obs, self.macro_switch)
        start = self.sim.env.now
        total, discounted, slots = 0.0, 0.0, 0
        while self.obs is not None:
            mv = macro.next_move(self.obs)
            if mv is None:
                if slots == 0:  # the chosen target needs no slot (e.g. already emptied): park instead
                    macro = Macro("park")
                    continue
                break
            offset = self._elapsed_slots(start)  # recharges earlier in the macro count as time
            r = self._slot(mv)
            total += r
            discounted += self.gamma**offset * r
            slots += 1
        features, reward, terminated, truncated, info = self._outcome(total)
        info.update(slots=slots, elapsed_slots=self._elapsed_slots(start), discounted_reward=discounted)
        return features, reward, terminated, truncated, info
