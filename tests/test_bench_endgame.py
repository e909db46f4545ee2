"""bench/endgame_rollout.py (an experiment, docs/dqn.md "An end game by rollouts"): its fluid model
predicts the end of a real episode, and the end game is deterministic, never depletes and plays
the base planner outside its window."""

from __future__ import annotations

import importlib.util

import pytest

from planners.registry import make_planner
from simulator.metrics import episode_metrics
from simulator.model import Simulation
from simulator.scenario import load_scenario
from tests.support import ROOT


def _bench():
    spec = importlib.util.spec_from_file_location("endgame_rollout", ROOT / "bench" / "endgame_rollout.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("seed", [2, 3])  # (on seed 1 nothing is collected in those slots)
def test_the_fluid_model_predicts_the_last_slots_of_a_real_episode(seed):
    bench = _bench()
    s = load_scenario(ROOT / "scenarios" / "paper.yaml").with_seed(seed)
    lookahead = make_planner("lookahead")
    sim = Simulation(s, None, record=False)
    obs, predicted, without_inflow = sim.begin(), None, None
    while obs is not None:
        move = lookahead.decide(obs).move
        if predicted is None and obs.horizon_s - obs.time_s <= 20 * obs.slot_s:
            model = bench.FluidModel(obs, s.mobile.recharge_power_w, sim.energy_used_j)
            predicted = model.value(move, lookahead)
            model.rates = [0.0] * len(model.rates)  # the data still to come matters: a model without it is off
            without_inflow = model.value(move, lookahead)
        obs = sim.step(move)
    actual = episode_metrics(sim)["bits_per_joule"]
    assert predicted == pytest.approx(actual, rel=1e-3)
    assert without_inflow != pytest.approx(actual, rel=1e-3)


def test_the_end_game_is_deterministic_safe_and_the_base_outside_its_window():
    bench = _bench()
    s = load_scenario(ROOT / "scenarios" / "paper.yaml").model_copy(update={"horizon_s": 3600.0})
    runs = []
    for _ in range(2):
        planner = bench.EndGame(s, "lookahead", "lookahead", window=30, margin=0.0, oracle=False)
        sim = Simulation(s, planner, record=True)
        planner.sim = sim
        runs.append((episode_metrics(sim.run()), planner.moves))
    (m, moves), (m2, moves2) = runs
    assert m == m2 and moves == moves2 and not m["depleted"]
    base = Simulation(s, make_planner("lookahead"), record=True).run()
    played = [a for a in base.trace.action if a != "recharge"]
    assert played[:40] == [mv.value for mv in moves[:40]]  # 40 slots end 1,600 s in; the window opens at 2,400 s
    assert played != [mv.value for mv in moves]  # and in the window the end game plays its own
