"""``lookahead-macro``: lookahead's pick flown through dqn-target's macros, no network."""

from __future__ import annotations

import json
import shutil

import pytest

from planners import make_planner
from planners.dqn.planner import MODELS, DQNTargetPlanner
from planners.lookahead import LookaheadPlanner
from planners.lookahead_macro import SHIPPED_SWITCH, LookaheadMacroPlanner
from simulator.episode import run_episode
from simulator.model import Simulation
from simulator.scenario import load_scenario
from simulator.trace import TRACE_FIELDS


def _short(name: str, hours: float, seed: int):
    s = load_scenario(f"scenarios/{name}.yaml")
    return s.model_copy(update={"horizon_s": hours * 3600.0}).with_seed(seed)


def _expert_only_model(tmp_path):
    """The shipped dqn-target model told to keep lookahead's pick wherever it is open
    (``config.deviate_margin`` 100, far above any gap between its Q values)."""
    stem = tmp_path / "expert"
    shutil.copy(MODELS / "target.safetensors", stem.with_suffix(".safetensors"))
    meta = json.loads((MODELS / "target.json").read_text())
    meta["config"]["deviate_margin"] = 100.0
    stem.with_suffix(".json").write_text(json.dumps(meta))
    return stem


@pytest.mark.parametrize("name,hours,seed", [("burst", 6, 3), ("paper", 6, 2)])  # hover; four moves only
def test_it_flies_the_shipped_model_told_to_keep_lookaheads_pick(tmp_path, name, hours, seed):
    s = _short(name, hours, seed)
    ours, _ = run_episode(s, LookaheadMacroPlanner(), record=True)
    theirs, _ = run_episode(s, DQNTargetPlanner(model=_expert_only_model(tmp_path), end_game=False), record=True)
    assert len(ours.trace) == len(theirs.trace) > 100
    for field in TRACE_FIELDS:
        assert (ours.trace.column(field) == theirs.trace.column(field)).all(), field


def test_each_new_macro_heads_for_lookaheads_first_stop_or_parks():
    s = _short("migration", 4, 5)
    observations = []
    Simulation(s, make_planner("greedy"), on_slot=lambda sim: observations.append(sim.observe())).run()
    look = LookaheadPlanner()
    relay_picks = parks = 0
    for obs in observations[::7]:
        (decision,) = LookaheadMacroPlanner().decide_batch([obs])
        stop, now, _ = look.plan(obs)
        if stop is None or not now:
            assert decision.target_kind == "safe_spot" and decision.target in obs.safe_spots  # (it had no cell)
            parks += 1
        else:
            assert decision.target == [obs.relays.x[stop], obs.relays.y[stop]]
            relay_picks += 1
    assert relay_picks > 10 and parks > 10  # both kinds of macro were checked


def test_the_macro_switch_defaults_to_the_shipped_models_and_is_checked():
    shipped = json.loads((MODELS / "target.json").read_text())["run"]["macro_switch"]
    assert LookaheadMacroPlanner().macro_switch == SHIPPED_SWITCH == shipped
    assert LookaheadMacroPlanner(macro_switch=None).macro_switch is None
    for bad in (0, 1.0, -0.2, "0.5", True):
        with pytest.raises(ValueError, match="macro_switch"):
            LookaheadMacroPlanner(macro_switch=bad)


def test_registered_not_learned_deterministic_and_costly():
    a, b = make_planner("lookahead-macro"), make_planner("lookahead-macro")
    assert not a.learned and a.costly and a.model_stem() is None
    s = _short("diurnal", 3, 4)
    _, first = run_episode(s, a, record=False)
    _, again = run_episode(s, a, record=False)  # run_episode resets the macro
    _, other = run_episode(s, b, record=False)
    assert first == again == other
    assert not first["depleted"] and first["collection_ratio"] > 0.5
