"""The DQN planners on the fast encoder decide exactly as on the reference encoder + the module's
own forward pass, one at a time and in batches (one vectorised encoding, one forward pass)."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

import tests.dqn_reference_encoding as ref
from planners.dqn import checkpoint as ck
from planners.dqn.macro import Macro
from planners.dqn.network import QNetwork
from planners.dqn.planner import DQNPlanner, DQNTargetPlanner
from planners.dqn.macro import macro_for
from planners.dqn.worlds import random_world
from planners.greedy import GreedyPlanner
from planners.random_walk import RandomPlanner
from simulator.moves import MOVE_ORDER
from simulator.scenario import load_scenario
from tests.test_dqn_encoding import _record


@pytest.fixture(scope="module")
def observations() -> list:
    obs: list = []
    for name in ("diurnal", "burst", "large"):
        s = load_scenario(f"scenarios/{name}.yaml")
        obs += _record(s.model_copy(update={"horizon_s": 4 * 3600.0}), GreedyPlanner(), 40)
    rng = np.random.default_rng(5)
    for i in range(3):
        obs += _record(random_world(rng, horizon_s=2 * 3600.0, hover=i != 1), RandomPlanner(seed=i), 30)
    return obs


def _module_best(net, features: np.ndarray, mask: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        q = net(torch.from_numpy(features))
    return q.masked_fill(~torch.from_numpy(mask), float("-inf")).argmax(dim=1).numpy()


def test_dqn_planner_matches_reference_path(observations):
    p = DQNPlanner(epsilon=0.0)  # the shipped model, purely greedy
    ref_f = np.stack([ref.encode_moves(o)[0] for o in observations])
    ref_m = np.stack([ref.encode_moves(o)[1] for o in observations])
    want_batch = [MOVE_ORDER[int(a)] for a in _module_best(p.net, ref_f, ref_m)]
    assert [d.move for d in p.decide_batch(observations)] == want_batch
    for o, f, m in zip(observations, ref_f, ref_m):
        assert p.decide(o).move == MOVE_ORDER[int(_module_best(p.net, f[None], m[None])[0])]


def test_dqn_target_planner_batch_is_fresh_decisions(observations):
    p = DQNTargetPlanner()  # the shipped model
    p.decide(observations[0])
    kept = copy.copy(p.macro)
    batch = p.decide_batch(observations)
    assert p.macro == kept  # its own episode is untouched
    singles = []
    for o in observations:
        fresh = copy.copy(p)
        fresh.reset()
        singles.append(fresh.decide(o))
        # and the choice is the reference encoder's + the module's forward pass
        f, m, cand = ref.encode_targets(o)
        action = int(_module_best(p.net, f[None], m[None])[0])
        want = macro_for(action, cand, o)
        if want.next_move(o) is None:
            want = Macro("park")
            want.next_move(o)
        assert fresh.macro == want
    assert batch == singles


@pytest.mark.parametrize("dueling", [False, True])
def test_fast_forward_equals_module_forward(tmp_path, observations, dueling):
    spec = ck.KINDS["moves"]
    torch.manual_seed(3)
    net = QNetwork(spec["obs_dim"], spec["n_actions"], (64, 32, 16), dueling)
    ck.write_model(net, ck.model_meta("moves", {"hidden": [64, 32, 16], "dueling": dueling}, ["test"]), tmp_path / "m")
    p = DQNPlanner(model=tmp_path / "m")
    f = np.stack([ref.encode_moves(o)[0] for o in observations])
    m = np.stack([ref.encode_moves(o)[1] for o in observations])
    np.testing.assert_array_equal(p._best(f, m), _module_best(p.net, f, m))
    assert p._layers() is not None  # the fast path was the one taken
