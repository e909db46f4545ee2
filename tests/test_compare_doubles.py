"""Planner test doubles for the compare tests, importable by sweep workers as
``test_compare_doubles:ExplodingPlanner`` (PYTHONPATH=tests). Kept light: workers import it."""

from __future__ import annotations

import os

from planners.greedy import GreedyPlanner


class ExplodingPlanner(GreedyPlanner):
    """Greedy, except that on odd seeds it raises ten minutes into the episode."""

    name = "exploding"
    description = "raises on odd seeds (test double for a planner that crashes)"
    seed = 0

    def reset(self, seed=None):
        self.seed = seed if seed is not None else 0

    def decide(self, obs):
        if self.seed % 2 == 1 and obs.time_s > 600:
            raise RuntimeError(f"boom on seed {self.seed}")
        return super().decide(obs)


class SuicidalPlanner(ExplodingPlanner):
    """Kills its own process (like a crash in native code) on odd seeds ten minutes in."""

    description = "exits its process on odd seeds (test double for a native crash)"

    def decide(self, obs):
        if self.seed % 2 == 1 and obs.time_s > 600:
            os._exit(3)
        return GreedyPlanner.decide(self, obs)


def test_the_doubles_misbehave_only_on_odd_seeds(tiny):
    import pytest

    from simulator.episode import run_episode

    s = tiny(horizon_s=900.0)
    _, m = run_episode(s.with_seed(2), ExplodingPlanner(), record=False)
    assert m["slots"] > 0
    with pytest.raises(RuntimeError, match="boom on seed 3"):
        run_episode(s.with_seed(3), ExplodingPlanner(), record=False)
