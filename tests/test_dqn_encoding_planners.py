"""The DQN planners decide on the golden features (tests/data/encoding_golden.npz) + the network's own
forward pass, one at a time and in batches (one vectorised encoding, one forward pass)."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from planners.dqn import checkpoint as ck
from planners.dqn.macro import Macro, macro_for
from planners.dqn.network import QNetwork
from planners.dqn.planner import DQNPlanner, DQNTargetPlanner
from simulator.moves import MOVE_ORDER
from tests.test_dqn_encoding import GOLDEN, Golden

MOVES_V1_MODEL = DQNPlanner.models_dir / "moves-v1"  # dqn's model before moves-plans-v1, kept to compare


@pytest.fixture(scope="module")
def golden() -> Golden:
    return Golden(GOLDEN)


@pytest.fixture(scope="module")
def recorded(golden) -> np.ndarray:
    """Rows of observations recorded from simulator runs (reachable states), every second one."""
    return np.flatnonzero(~golden["edge_case"])[::2]


def _module_best(net, features: np.ndarray, mask: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        q = net(torch.from_numpy(features))
    return q.masked_fill(~torch.from_numpy(mask), float("-inf")).argmax(dim=1).numpy()


def test_dqn_planner_decides_on_golden_features(golden, recorded):
    p = DQNPlanner(model=MOVES_V1_MODEL, epsilon=0.0)  # the moves-v1 model the golden features are for
    observations = [golden.observations[i] for i in recorded]
    features, mask = golden["moves_features"][recorded], golden["moves_mask"][recorded]
    want = [MOVE_ORDER[int(a)] for a in _module_best(p.net, features, mask)]
    assert [d.move for d in p.decide_batch(observations)] == want
    assert [p.decide(o).move for o in observations] == want


def test_shipped_dqn_planner_decides_on_its_encoding_greedily(golden, recorded):
    p = DQNPlanner()  # the shipped model (moves-plans-v1), greedy by default
    assert p.epsilon == 0.0 and p.encoding.version == "moves-plans-v1"
    observations = [golden.observations[i] for i in recorded]
    features, mask = p.encoding.encode_batch(observations)
    want = [MOVE_ORDER[int(a)] for a in _module_best(p.net, features, mask)]
    assert [d.move for d in p.decide_batch(observations)] == want
    assert [p.decide(o).move for o in observations] == want


def test_dqn_target_planner_batch_is_fresh_decisions_on_golden_features(golden, recorded):
    p = DQNTargetPlanner()  # the shipped model
    observations = [golden.observations[i] for i in recorded]
    p.decide(observations[0])
    kept = copy.copy(p.macro)
    batch = p.decide_batch(observations)
    assert p.macro == kept  # its own episode is untouched
    singles = []
    for i, o in zip(recorded, observations):
        fresh = copy.copy(p)
        fresh.reset()
        singles.append(fresh.decide(o))
        # and the choice is the encoding's features (the golden ones for targets-v2) + the module's
        # forward pass
        if p.encoding.version == "targets-v2":
            f, m, cand = golden["targets_features"][i], golden["targets_mask"][i], golden.candidates(i)
        else:
            f, m, cand = p.encoding.encode(o)
        action = int(_module_best(p.net, f[None], m[None])[0])
        want = macro_for(action, cand, o, p.macro_switch)
        if want.next_move(o) is None:
            want = Macro("park")
            want.next_move(o)
        assert fresh.macro == want
    assert batch == singles


@pytest.mark.parametrize("dueling", [False, True])
def test_planner_forward_equals_module_forward(tmp_path, golden, dueling):
    spec = ck.KINDS["moves"]
    torch.manual_seed(3)
    net = QNetwork(spec["obs_dim"], spec["n_actions"], (64, 32, 16), dueling)
    meta = ck.model_meta("moves", {"hidden": [64, 32, 16], "dueling": dueling}, ["test"])
    ck.write_model(net, meta, tmp_path / "m")
    p = DQNPlanner(model=tmp_path / "m")
    f, m = golden["moves_features"], golden["moves_mask"]
    np.testing.assert_array_equal(p._best(f, m), _module_best(p.net, f, m))
