"""The ``plans`` target encoding and the ``relative`` reward: the candidates are lookahead's, the
shares are its plan scores, the batch equals one at a time, and energy is priced at the documented
share of the bits per joule lookahead foresees."""

from __future__ import annotations

import numpy as np
import pytest

from planners.dqn.encoding import CANDIDATE_FEATURES, CANDIDATES, N_GLOBAL, TARGETS_DIM, encode_targets
from planners.dqn.encoding_plans import PLAN_FEATURES, PLANS_DIM, encode_plans, encode_plans_batch, foreseen_best
from planners.dqn.env import CollectorSimEnv
from planners.dqn.encodings import target_encoding
from planners.dqn.target_env import TargetEnv
from planners.lookahead import LookaheadPlanner
from tests.support import greedy_visited
from tests.test_lookahead import observation


def _plan_block(features: np.ndarray) -> np.ndarray:
    return features[TARGETS_DIM: TARGETS_DIM + CANDIDATES * PLAN_FEATURES].reshape(CANDIDATES, PLAN_FEATURES)


def test_candidates_and_shares_are_lookaheads():
    # a full relay far away, a half-full one near, an empty one: lookahead ranks by round-trip value
    obs = observation([(11, 11, 2.0e6, 2.0e6, 0.0), (6, 6, 1.0e6, 2.0e6, 0.0), (2, 9, 0.0, 2.0e6, 3600.0)])
    features, mask, cand = encode_plans(obs)
    la = LookaheadPlanner()
    order, now, later = la.first_stop_values(obs)
    assert features.shape == (PLANS_DIM,) and features.dtype == np.float32
    assert cand.tolist() == order.tolist()
    assert 2 not in cand.tolist()  # nothing in it and no overflow risk: not worth a plan
    block = _plan_block(features)
    best = max(now.max(), later.max())
    assert np.allclose(block[: len(cand), 0], np.where(now > 0, now / best, 0.0))
    assert np.allclose(block[: len(cand), 1], np.where(later > 0, later / best, 0.0))
    assert block.max() == pytest.approx(1.0)  # the best plan's own share
    assert not block[len(cand):].any()  # empty candidate slots stay zero
    stop, starts_now, score = la.plan(obs)
    assert score == pytest.approx(best)
    picks = np.flatnonzero(block[:, 2])
    if starts_now:
        assert cand[picks].tolist() == [stop] and features[-2] == 0
    else:
        assert len(picks) == 0 and features[-2] == 1
    assert features[-1] == 1
    # the first TARGETS_DIM features are the targets encoding of the same candidates
    same, same_mask, _ = encode_targets(obs, order=cand)
    assert np.array_equal(features[:TARGETS_DIM], same) and np.array_equal(mask, same_mask)


def test_nothing_to_collect_gives_zero_plan_features():
    obs = observation([(8, 8, 0.0, 2.0e6, 3600.0)], time=3600.0)
    features, mask, cand = encode_plans(obs)
    assert len(cand) == 0 and mask.tolist() == [True] + [False] * CANDIDATES
    assert not features[TARGETS_DIM:].any() and foreseen_best(obs) == 0.0


def test_batch_equals_one_at_a_time_on_random_worlds():
    observations = greedy_visited(seed=5, count=4, most_steps=40)
    features, masks, cands = encode_plans_batch(observations)
    for i, obs in enumerate(observations):
        f, m, c = encode_plans(obs)
        assert np.array_equal(features[i], f) and np.array_equal(masks[i], m) and np.array_equal(cands[i], c)
    assert target_encoding("plans-v1").dim == PLANS_DIM == features.shape[1]
    assert PLANS_DIM == N_GLOBAL + CANDIDATES * (CANDIDATE_FEATURES + PLAN_FEATURES) + 2


def test_unknown_encoding_and_relative_reward_on_moves_are_refused():
    with pytest.raises(ValueError, match="encoding 'nope'"):
        target_encoding("nope")
    with pytest.raises(ValueError, match="only the target env"):
        CollectorSimEnv(None, reward="relative")


def test_relative_reward_prices_energy_at_the_share_of_foreseen_bits_per_joule():
    env = TargetEnv(None, reward="relative", price_share=0.5, encoding="plans-v1", window_s=3600.0)
    env.reset(seed=3)
    start_best = foreseen_best(env.obs)
    assert env._foreseen[1] == (1 if start_best > 0 else 0)
    total, count = env._foreseen
    rho = total / count if count else 0.0
    joules = 1000.0
    assert env._energy_cost(joules) == pytest.approx(0.5 * rho * joules / env._cap_ref)
    free = TargetEnv(None, reward="relative", price_share=0.0, encoding="plans-v1", window_s=3600.0)
    free.reset(seed=3)
    assert free._energy_cost(joules) == 0.0
    with pytest.raises(ValueError, match="price_share"):
        TargetEnv(None, reward="relative", price_share=-1.0)
