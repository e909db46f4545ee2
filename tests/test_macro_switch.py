"""A relay macro with ``switch_below`` (a model's ``run.macro_switch``) ends on its way once lookahead
values heading for its relay far below its best plan, and a park macro once it so values waiting;
the env trains and the planner serves the same rule."""

from __future__ import annotations

import json

import pytest

from planners.dqn import checkpoint as ck
from planners.dqn.macro import Macro, outvalued
from planners.dqn.planner import DQNTargetPlanner
from planners.dqn.target_env import TargetEnv
from simulator.episode import run_episode
from simulator.scenario import load_scenario
from tests.test_dqn_planner import greedy_env_episode, random_model
from tests.test_lookahead import observation


def _walk(macro: Macro, obs, slots: int) -> list:
    """The macro's moves over up to ``slots`` slots (relays unchanged), until it ends (None)."""
    out = []
    for _ in range(slots):
        mv = macro.next_move(obs)
        out.append(mv)
        if mv is None:
            break
        x, y = obs.position
        obs = obs.model_copy(update={"position": [x + mv.delta[0], y + mv.delta[1]]})
    return out


def test_a_relay_macro_ends_on_its_way_once_another_plan_is_far_better():
    # relay 0 far away with little data, relay 1 near with a full buffer
    obs = observation([(11, 11, 2.0e5, 2.0e7, 0.0), (5, 8, 1.9e7, 2.0e7, 0.0)], position=(5, 5))
    assert outvalued(obs, 0, 0.5) and not outvalued(obs, 1, 0.5)
    assert not outvalued(obs, 0, 0.999)  # any plan that collects is within a factor of 1000 here
    switching = _walk(Macro("relay", relay_id=0, switch_below=0.5), obs, 6)
    assert switching[0] is not None and switching[1] is None  # one move (no check before it), then it ends
    committed = _walk(Macro("relay", relay_id=0), obs, 6)
    assert None not in committed  # without the rule it keeps heading for relay 0
    assert switching[0] == committed[0]
    assert None not in _walk(Macro("relay", relay_id=1, switch_below=0.5), obs, 2)  # the best plan's relay: no switch


def test_a_park_macro_ends_once_serving_a_relay_now_is_far_better_than_waiting():
    # a full relay next to the node, the pad ten steps away: waiting loses what overflows
    far = observation([(10, 11, 2.0e7, 2.0e7, 0.0), (1, 1, 1.0e5, 2.0e7, 3000.0)], position=(10, 10), spots=((0, 0),))
    assert outvalued(far, None, 0.5) and not outvalued(far, None, 0.999)
    switching = _walk(Macro("park", switch_below=0.5), far, 6)
    assert switching[0] is not None and switching[1] is None  # one move towards the pad, then it ends
    committed = _walk(Macro("park"), far, 6)
    assert None not in committed and switching[0] == committed[0]  # without the rule: on to the pad
    # on the pad, the relays just emptied: waiting is the best plan, the macro parks to its end
    idle = observation([(9, 9, 1.0e4, 2.0e7, 3590.0), (11, 11, 1.0e4, 2.0e7, 3590.0)], position=(5, 5))
    assert not outvalued(idle, None, 0.5)
    parked = _walk(Macro("park", switch_below=0.5), idle, 20)
    assert parked == _walk(Macro("park"), idle, 20) and parked[-1] is None and len(parked) > 2


def _with_switch(path, h: float):
    meta = json.loads(path.with_suffix(".json").read_text())
    meta["run"] = {"macro_switch": h}
    path.with_suffix(".json").write_text(json.dumps(meta))


def test_the_planner_serves_the_switch_the_env_trains_with(tmp_path):
    s = load_scenario("scenarios/burst.yaml").model_copy(update={"horizon_s": 2 * 3600.0}).with_seed(3)
    path, net = random_model(tmp_path, "targets", seed=2)
    _, plain = run_episode(s, DQNTargetPlanner(model=path, end_game=False), record=False)
    _with_switch(path, 0.3)
    planner = DQNTargetPlanner(model=path, end_game=False)
    assert planner.macro_switch == 0.3
    _, served = run_episode(s, planner, record=False)
    trained = greedy_env_episode(TargetEnv(s, macro_switch=0.3), net, seed=3)
    keys = ("data_collected_bits", "energy_used_j", "slots", "distance_m", "total_reward")
    for key in keys:
        assert served[key] == trained[key], key
    assert any(served[k] != plain[k] for k in keys)  # the rule changed this episode


@pytest.mark.parametrize("bad", [0, 1, 1.5, True, "0.5"])
def test_a_model_with_a_bad_macro_switch_is_refused(tmp_path, bad):
    path, _ = random_model(tmp_path, "targets", seed=1)
    _with_switch(path, bad)
    with pytest.raises(ck.CheckpointError, match="macro_switch"):
        DQNTargetPlanner(model=path)


def test_the_env_refuses_a_bad_switch_and_a_switch_makes_a_planner_costly(tmp_path):
    with pytest.raises(ValueError, match="macro_switch"):
        TargetEnv(None, macro_switch=1.5)
    path, _ = random_model(tmp_path, "targets", seed=1)
    assert not DQNTargetPlanner(model=path).costly  # targets-v2 alone runs no lookahead
    _with_switch(path, 0.5)
    assert DQNTargetPlanner(model=path).costly
    meta = json.loads(path.with_suffix(".json").read_text())
    meta["run"] = [0.5]
    path.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(ck.CheckpointError, match="run must be an object"):
        DQNTargetPlanner(model=path)
