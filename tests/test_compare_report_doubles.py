"""A planner test double for the report tests, importable by sweep workers as
``test_compare_report_doubles:HoverPlanner`` (PYTHONPATH=tests). Kept light: workers import it.

It steps off the start cell (a safe spot, where hovering would be parking) and hovers there for
the rest of the episode, whatever it observes: every seed flies the same slots, so
``energy_used_j`` is one constant float on every seed (on ``static`` for 600 s: 100669.437 J, and
``np.mean`` of three of them is 1.5e-11 below it, the rounding of issue #14), while nothing is
collected, dropped or depleted."""

from __future__ import annotations

from planners.base import Planner
from simulator.moves import Move
from simulator.observation import Decision


class HoverPlanner(Planner):
    name = "hover"
    description = "one step east, then hovers (test double for a metric that is the same on every seed)"

    def decide(self, obs):
        return Decision(move=Move.east if obs.time_s < 1 else Move.hover)


def test_the_double_uses_the_same_energy_on_every_seed(tmp_path):
    import numpy as np

    from simulator.episode import run_episode
    from simulator.scenario import load_scenario
    from tests.support import short_copy

    s = load_scenario(short_copy(tmp_path, "static", horizon_s=600))
    energy = [run_episode(s.with_seed(s.seed + i), HoverPlanner(), record=False)[1]["energy_used_j"] for i in range(3)]
    assert len(set(energy)) == 1 and energy[0] > 0
    assert np.mean(energy) != energy[0]  # the round-off that made the report crash
