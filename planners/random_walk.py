"""Random: a uniformly random legal move each slot, with the same energy guard as the static
planners (heads for the nearest safe spot when the way back would no longer be affordable), so it
is a baseline for collection rather than for crashing.

It is stateless: the draw is seeded from the planner's seed, the time and the position, so the
same observation always gets the same move, in-process or over HTTP.
"""

from __future__ import annotations

import numpy as np

from planners.base import SeededPlanner
from planners.greedy import go_recharge
from planners.navigation import affordable, decision, legal_moves, nearest_safe_steps
from simulator.observation import Decision, Observation


class RandomPlanner(SeededPlanner):
    name = "random"
    description = "uniform random legal move, with the energy guard"

    def __init__(self, seed: int = 0):
        self.seed = seed

    def decide(self, obs: Observation) -> Decision:
        x, y = obs.position
        back, _ = nearest_safe_steps(x, y, obs)
        if not affordable(obs, back + 2):
            return go_recharge(obs)
        moves = legal_moves(obs)
        key = [self.seed, int(round(obs.time_s * 1000)), x, y]
        pick = np.random.default_rng(key).integers(len(moves))
        return decision(moves[int(pick)])
