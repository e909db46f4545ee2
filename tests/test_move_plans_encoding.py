"""The ``moves-plans`` four-move encoding: ``moves-v1`` plus lookahead's move and target, lookahead's
move always open; one at a time equals the batch; the env labels exactly the flagged move (the
shipped model deciding on it: tests/test_dqn_encoding_planners.py)."""

from __future__ import annotations

import numpy as np
import pytest

from planners.dqn.encoding import MOVES_DIM, N_MOVES, encode_moves
from planners.dqn.encoding_move_plans import (
    MOVE_PLANS_DIM,
    MOVE_PLANS_VERSION,
    encode_move_plans,
    encode_move_plans_batch,
    lookahead_moves,
)
from planners.dqn.encodings import move_encoding
from planners.dqn.env import CollectorSimEnv
from planners.lookahead import LookaheadPlanner
from simulator.moves import MOVE_ORDER
from tests.support import greedy_visited
from tests.test_lookahead import observation


def test_lookaheads_move_and_target_are_in_the_features():
    obs = observation([(11, 11, 2.0e6, 2.0e6, 0.0), (6, 6, 1.0e6, 2.0e6, 0.0)])
    features, mask = encode_move_plans(obs)
    base, base_mask = encode_moves(obs)
    assert features.shape == (MOVE_PLANS_DIM,) and features.dtype == np.float32
    assert np.array_equal(features[:MOVES_DIM], base)
    choice = LookaheadPlanner().decide(obs)
    move = MOVE_ORDER.index(choice.move)
    flags = features[MOVES_DIM:MOVES_DIM + N_MOVES]
    assert flags.tolist() == [1.0 if i == move else 0.0 for i in range(N_MOVES)]
    assert lookahead_moves(features[None]).tolist() == [move]
    assert mask[move] and np.array_equal(mask | base_mask, mask)  # opens lookahead's move, closes nothing
    x, y = obs.position
    tx, ty = choice.target
    change = features[MOVES_DIM + N_MOVES:MOVES_DIM + 2 * N_MOVES]
    assert change[move] == -1.0  # its own move heads for its target
    assert features[-1] == pytest.approx((abs(tx - x) + abs(ty - y)) / obs.grid_size)
    assert features[-3] == (choice.target_kind == "relay") and features[-2] == (choice.target_kind == "safe_spot")


def test_batch_equals_one_at_a_time_and_the_move_is_always_open():
    observations = greedy_visited(seed=11, count=6, most_steps=60)
    features, masks = encode_move_plans_batch(observations)
    assert features.shape == (len(observations), MOVE_PLANS_DIM)
    for i, obs in enumerate(observations):
        f, m = encode_move_plans(obs)
        assert np.array_equal(features[i], f) and np.array_equal(masks[i], m)
        assert masks[i, lookahead_moves(f[None])[0]]
    assert move_encoding(MOVE_PLANS_VERSION).dim == MOVE_PLANS_DIM


def test_env_labels_the_flagged_move_and_plays_it_like_lookahead():
    env = CollectorSimEnv(None, window_s=3600.0, encoding=MOVE_PLANS_VERSION, expert=True, reward="efficiency")
    assert env.observation_space.shape == (MOVE_PLANS_DIM,)
    features, info = env.reset(seed=4)
    la = LookaheadPlanner()
    for _ in range(200):
        label = info["expert_action"]
        assert label == MOVE_ORDER.index(la.decide(env.obs).move) and info["action_mask"][label]
        features, _, terminated, truncated, info = env.step(label)
        if terminated or truncated:
            break
    with pytest.raises(ValueError, match="encoding 'moves-v9'"):
        CollectorSimEnv(None, encoding="moves-v9")
