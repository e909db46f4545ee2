"""A planner that keeps no observation is handed one Observation for the whole episode, updated in
place every slot: what it reads is what a fresh observation says, and the episode is the same."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from planners.greedy import GreedyPlanner
from planners.tsp import TSPPlanner
from simulator.metrics import episode_metrics
from simulator.model import Simulation
from simulator.outputs import trace_csv
from simulator.scenario import load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parent.parent


def scenario(name: str, hours: float, **replace: str):
    """A shipped file over ``hours``, with text replaced (e.g. a cluster's activation time)."""
    if not replace:
        s = load_scenario(ROOT / f"scenarios/{name}.yaml")
    else:
        text = (ROOT / f"scenarios/{name}.yaml").read_text()
        for old, new in replace.items():
            assert old in text
            text = text.replace(old, new)
        s = parse_scenario(yaml.safe_load(text))
    return s.model_copy(update={"horizon_s": hours * 3600.0})


def checked(planner_class):
    """``planner_class`` keeping no observation, checking each one against a fresh ``observe()``."""

    class Checked(planner_class):
        keeps_observations = False

        def __init__(self):
            super().__init__()
            self.sim: Simulation | None = None
            self.seen: set[int] = set()
            self.slots = 0

        def decide(self, obs):
            assert obs.model_dump() == self.sim.observe().model_dump()
            self.seen.add(id(obs))
            self.slots += 1
            return super().decide(obs)

    return Checked


class Keeping(GreedyPlanner):
    """A subclass that keeps what it is given (it does not say keeps_observations again)."""

    def __init__(self):
        self.kept = []

    def decide(self, obs):
        self.kept.append(obs)
        return super().decide(obs)


ACTIVATES_ON_A_SLOT = {"active_from_s: 21600": "active_from_s: 1200"}  # migration's late cluster


# migration: a relay switches on during a recharge (at 6 h) or at a slot (1200 s); all three:
# recharges (a sync off the slots) and collections; on_slot: an observe() from elsewhere between
# slots (it replaces the model's columns, which the observation handed out must follow)
@pytest.mark.parametrize("planner_class", [GreedyPlanner, TSPPlanner])
@pytest.mark.parametrize("name, hours, replace, peek", [
    ("migration", 8.0, {}, False), ("migration", 3.0, ACTIVATES_ON_A_SLOT, True), ("diurnal", 4.0, {}, True),
])
def test_the_reused_observation_reads_as_a_fresh_one_at_every_slot(planner_class, name, hours, replace, peek):
    planner = checked(planner_class)()
    on_slot = (lambda sim: sim.observe()) if peek else None
    sim = Simulation(scenario(name, hours, **replace), planner, record=True, on_slot=on_slot)
    planner.sim = sim
    sim.run()
    assert planner.slots == sim.slots > 100 and len(planner.seen) == 1
    assert sim.recharges > 0 and sum(sim.collections) > 0

    class Fresh(planner_class):  # the same planner, handed a new observation every slot
        pass

    plain = Simulation(scenario(name, hours, **replace), Fresh(), record=True, on_slot=on_slot).run()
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
def test_shipped_planners_that_keep_no_observation_are_handed_one_and_play_the_same_episode(monkeypatch, planner_class):
    class Fresh(planner_class):  # the same planner, handed a new observation every slot
        pass

    calls = []
    into = Simulation._observe_into
    monkeypatch.setattr(Simulation, "_observe_into", lambda self, obs, now: calls.append(now) or into(self, obs, now))
    for name in ("burst", "migration", "paper"):
        calls.clear()
        reused = Simulation(scenario(name, 6.0), planner_class(), record=True).run()
        assert len(calls) == reused.slots
        calls.clear()
        fresh = Simulation(scenario(name, 6.0), Fresh(), record=True).run()
        assert not calls
        assert trace_csv(reused) == trace_csv(fresh), name
        assert episode_metrics(reused) == episode_metrics(fresh), name
