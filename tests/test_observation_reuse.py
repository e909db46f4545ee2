"""A planner that keeps no observation is handed one Observation for the whole episode, updated in
place every slot: what it reads is what a fresh observation says, and the episode is the same."""

from __future__ import annotations

from pathlib import Path

import pytest

from planners.greedy import GreedyPlanner
from planners.tsp import TSPPlanner
from simulator.metrics import episode_metrics
from simulator.model import Simulation
from simulator.outputs import trace_csv
from simulator.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent


def scenario(name: str, hours: float):
    s = load_scenario(ROOT / f"scenarios/{name}.yaml")
    return s.model_copy(update={"horizon_s": hours * 3600.0})


class Checked(GreedyPlanner):
    """Greedy that keeps no observation, checking each one against a fresh ``observe()``."""

    keeps_observations = False

    def __init__(self):
        self.sim: Simulation | None = None
        self.seen: set[int] = set()
        self.slots = 0

    def decide(self, obs):
        assert obs.model_dump() == self.sim.observe().model_dump()
        self.seen.add(id(obs))
        self.slots += 1
        return super().decide(obs)


class Keeping(GreedyPlanner):
    """A subclass that keeps what it is given (it does not say keeps_observations again)."""

    def __init__(self):
        self.kept = []

    def decide(self, obs):
        self.kept.append(obs)
        return super().decide(obs)


# migration: a relay switches on at 6 h; both: recharges (a sync off the slots) and collections
@pytest.mark.parametrize("name, hours", [("migration", 8.0), ("diurnal", 4.0)])
def test_the_reused_observation_reads_as_a_fresh_one_at_every_slot(name, hours):
    planner = Checked()
    sim = Simulation(scenario(name, hours), planner, record=True)
    planner.sim = sim
    sim.run()
    assert planner.slots == sim.slots > 100 and len(planner.seen) == 1
    assert sim.recharges > 0 and sum(sim.collections) > 0
    plain = Simulation(scenario(name, hours), Keeping(), record=True).run()
    assert trace_csv(sim) == trace_csv(plain)
    assert episode_metrics(sim) == episode_metrics(plain)


def test_a_subclass_or_a_wrapped_decide_gets_a_new_observation_every_slot():
    keeping = Keeping()
    Simulation(scenario("diurnal", 1.0), keeping, record=False).run()
    assert len({id(o) for o in keeping.kept}) == len(keeping.kept) > 100
    times = [o.time_s for o in keeping.kept]
    assert times == sorted(set(times))  # each kept observation still says its own slot

    wrapped, kept = GreedyPlanner(), []
    inner = wrapped.decide
    wrapped.decide = lambda obs: kept.append(obs) or inner(obs)
    Simulation(scenario("diurnal", 1.0), wrapped, record=False).run()
    assert len({id(o) for o in kept}) == len(kept) > 100


@pytest.mark.parametrize("planner_class", [GreedyPlanner, TSPPlanner])
def test_shipped_planners_that_keep_no_observation_play_the_same_episode(planner_class):
    class Fresh(planner_class):  # the same planner, handed a new observation every slot
        pass

    for name in ("burst", "migration", "paper"):
        reused = Simulation(scenario(name, 6.0), planner_class(), record=True).run()
        fresh = Simulation(scenario(name, 6.0), Fresh(), record=True).run()
        assert trace_csv(reused) == trace_csv(fresh), name
        assert episode_metrics(reused) == episode_metrics(fresh), name
