"""The end game by rollouts (planners.end_game) that dqn-target plays in the last 100 slots: its
fluid model predicts the end of a real episode, it plays the planner's own moves outside its window
and without the Observation fields it needs, and it is deterministic and never depletes. The
bench's oracle variant (bench/endgame_rollout.py) is deterministic and safe too."""

from __future__ import annotations

import importlib.util

import pytest

from planners.end_game import EndGame, FluidModel, has_model_inputs
from planners.registry import make_planner
from simulator.metrics import episode_metrics
from simulator.model import Simulation
from simulator.scenario import load_scenario
from tests.support import ROOT


def _paper(horizon_s: float | None = None, seed: int = 1):
    s = load_scenario(ROOT / "scenarios" / "paper.yaml").with_seed(seed)
    return s if horizon_s is None else s.model_copy(update={"horizon_s": horizon_s})


def _played(sim: Simulation) -> list[str]:
    return [a for a in sim.trace.action if a != "recharge"]


@pytest.mark.parametrize("seed", [2, 3])  # (on seed 1 nothing is collected in those slots)
def test_the_fluid_model_predicts_the_last_slots_of_a_real_episode(seed):
    lookahead = make_planner("lookahead")
    sim = Simulation(_paper(seed=seed), None, record=False)
    obs, predicted, without_inflow = sim.begin(), None, None
    while obs is not None:
        move = lookahead.decide(obs).move
        if predicted is None and obs.horizon_s - obs.time_s <= 20 * obs.slot_s:
            assert obs.energy_used_j == sim.energy_used_j and obs.recharge_power_w == 100.0  # the sim fills both
            model = FluidModel(obs)
            predicted = model.value(move, lookahead)
            model.rates = [0.0] * len(model.rates)  # the data still to come matters: a model without it is off
            without_inflow = model.value(move, lookahead)
        obs = sim.step(move)
    actual = episode_metrics(sim)["bits_per_joule"]
    assert predicted == pytest.approx(actual, rel=1e-3)
    assert without_inflow != pytest.approx(actual, rel=1e-3)


def test_dqn_target_plays_its_macros_until_the_window_then_its_end_game_deterministically():
    s = _paper(horizon_s=180 * 40.0)  # 180 slots of 40 s: the window is the last 100
    runs = [Simulation(s, make_planner(name), record=True).run() for name in ("dqn-target", "dqn-target", "dqn-target-no-end-game")]
    with_end, again, without = (_played(sim) for sim in runs)
    assert with_end == again and episode_metrics(runs[0]) == episode_metrics(runs[1])
    assert not any(episode_metrics(sim)["depleted"] for sim in runs)
    times = [t for t, a in zip(runs[0].trace.time_s, runs[0].trace.action) if a != "recharge"]
    before = sum(t < s.horizon_s - 100 * 40.0 - 1e-6 for t in times)
    assert before >= 70 and with_end[:before] == without[:before]
    assert with_end != without  # in the window it plays moves of its own


def test_without_the_fields_it_needs_there_is_no_end_game():
    s = _paper(horizon_s=60 * 40.0)  # every slot inside the window
    sim = Simulation(s, None, record=False)
    obs, eg, lookahead, seen = sim.begin(), EndGame(), make_planner("lookahead"), 0
    while obs is not None:
        move = lookahead.decide(obs).move
        bare = obs.model_copy(update={"energy_used_j": None})
        assert has_model_inputs(obs) and not has_model_inputs(bare) and eg.better_move(bare, move) is None
        seen += eg.better_move(obs, move) is not None
        obs = sim.step(move)
    assert seen > 0  # with them, it does change some moves of these 60 slots


def test_the_end_game_never_runs_the_battery_out():
    """Small batteries: 10 to 14 moves between recharges, the whole horizon inside the window."""
    for battery in (7_000, 8_400, 9_800):
        s = _paper(horizon_s=90 * 40.0)
        s = s.model_copy(update={"mobile": s.mobile.model_copy(update={"battery_j": float(battery)})})
        m = episode_metrics(Simulation(s, make_planner("lookahead-end-game"), record=False).run())
        assert not m["depleted"] and m["data_collected_bits"] > 0


def _bench():
    spec = importlib.util.spec_from_file_location("endgame_rollout", ROOT / "bench" / "endgame_rollout.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_benchs_oracle_end_game_is_deterministic_safe_and_the_base_outside_its_window():
    bench = _bench()
    s = _paper(horizon_s=3600.0)
    runs = []
    for _ in range(2):
        planner = bench.EndGameBench(s, "lookahead", "lookahead", window=30, margin=0.0, oracle=True)
        sim = Simulation(s, planner, record=True)
        runs.append((episode_metrics(sim.run()), planner.moves))
    (m, moves), (m2, moves2) = runs
    assert m == m2 and moves == moves2 and not m["depleted"]
    played = _played(Simulation(s, make_planner("lookahead"), record=True).run())
    assert played[:40] == [mv.value for mv in moves[:40]]  # 40 slots end 1,600 s in; the window opens at 2,400 s
    assert played != [mv.value for mv in moves]  # and in the window the end game plays its own


def test_a_slot_below_the_clocks_resolution_cannot_keep_a_rollout_going():
    """A client's slot of 1e-12 s at 1e7 s: adding it leaves the time where it was, and parking on
    the pad takes nothing from the battery, so a rollout looped for ever before its slots were counted."""
    s = load_scenario(ROOT / "scenarios" / "diurnal.yaml")
    obs = Simulation(s, None, record=False).begin()
    assert list(obs.position) in obs.safe_spots
    late = type(obs).model_validate({**obs.model_dump(mode="json"), "slot_s": 1e-12, "time_s": 1e7,
                                     "horizon_s": 1e7, "energy_used_j": 1e5})
    assert EndGame().plays(late)
    assert FluidModel(late).value("hover", make_planner("lookahead")) >= 0  # it returns


def test_reception_is_paid_from_the_battery_as_in_the_simulator():
    """The last slot, 1.5 kJ left, 1 mJ a bit: flying onto the relay leaves 500 J, which the
    reception of its 1 Mbit would take to zero off the pad. The model charged reception without a
    cap and played that move (a review found it: the simulator then ends the episode depleted)."""
    from simulator.observation import Observation

    obs = Observation.model_validate({
        "grid_size": 10, "cell_m": 100.0, "time_s": 990.0, "horizon_s": 1000.0, "slot_s": 10.0, "position": [5, 5],
        "energy_j": 1500.0, "battery_j": 200000.0, "move_energy_j": 1000.0, "hover_energy_j": 1000.0,
        "rx_j_per_bit": 1e-3, "link_rate_bps": 1e5, "range_cells": 0.0, "recharge_below": 0.5,
        "relays": {"id": [0], "x": [5], "y": [6], "buffered_bits": [1e6], "capacity_bits": [2e6], "collected_bits": [1e6],
                   "last_collected_s": [None], "last_visited_s": [None]},
        "safe_spots": [[0, 0]], "allowed_moves": ["north", "east", "south", "west", "hover"],
        "recharge_power_w": 100.0, "energy_used_j": 1e5})
    lookahead = make_planner("lookahead")
    assert FluidModel(obs).value("north", lookahead) == float("-inf")
    assert FluidModel(obs).value("south", lookahead) > 0
    assert make_planner("dqn-target").decide(obs).move != "north"


def test_a_rollout_into_a_corner_no_allowed_move_leaves_is_a_dead_end_not_a_crash():
    """allowed_moves ["north"]: the observation is valid, but a rollout reaches the top edge, where
    no allowed move stays on the grid (lookahead raised there; a review found dqn-target answered 422)."""
    sim = Simulation(_paper(horizon_s=60 * 40.0), None, record=False)
    obs = sim.begin()
    late = type(obs).model_validate({**obs.model_dump(mode="json"), "allowed_moves": ["north"], "position": [5, 5]})
    assert EndGame().plays(late)
    assert make_planner("dqn-target").decide(late).move == "north"
    assert make_planner("lookahead-end-game").decide(late).move == "north"
