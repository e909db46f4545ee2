"""Learning from lookahead (docs/dqn.md): the expert's action read back from the ``plans`` features
is lookahead's own decision, and DQfD's margin loss makes the greedy policy the expert's."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from planners.dqn.agent import DQNAgent
from planners.dqn.config import DQNConfig
from planners.dqn.encoding import CANDIDATES, N_TARGET_ACTIONS, PARK, TARGETS_DIM
from planners.dqn.encoding_plans import PLAN_FEATURES, PLANS_DIM, encode_plans, encode_plans_v2, lookahead_actions
from planners.dqn.worlds import random_world
from planners.lookahead import LookaheadPlanner
from simulator.model import Simulation


def _observations(world_seed: int, slots: int = 300):
    """The observations of a lookahead episode on a random world."""
    sim = Simulation(random_world(np.random.default_rng(world_seed), hover=None))
    la = LookaheadPlanner()
    obs = sim.begin()
    for _ in range(slots):
        if obs is None:
            break
        yield obs
        obs = sim.step(la.decide(obs).move)


def _without_picks(features: np.ndarray) -> np.ndarray:
    out = features.copy()
    out[TARGETS_DIM: TARGETS_DIM + CANDIDATES * PLAN_FEATURES].reshape(CANDIDATES, PLAN_FEATURES)[:, 2] = 0
    return out


@pytest.mark.parametrize("world_seed", [1, 4])
def test_the_expert_action_is_lookaheads_best_plan(world_seed):
    la = LookaheadPlanner()
    picked = set()
    for obs in _observations(world_seed):
        features, mask, cand = encode_plans_v2(obs)
        v1_features, v1_mask, _ = encode_plans(obs)
        action = int(lookahead_actions(features[None])[0])
        stop, now, _ = la.plan(obs)
        assert mask[action]  # plans-v2 opens the pick; otherwise it is plans-v1
        assert np.array_equal(_without_picks(features), _without_picks(v1_features))  # v1 flags ties by rank
        assert np.array_equal(mask, v1_mask | np.eye(len(mask), dtype=bool)[action])
        if action == PARK:  # the best plan parks first, or no plan collects
            assert stop is None or not now
        else:
            assert now and int(cand[action - 1]) == stop
        picked.add(action == PARK)
    assert picked == {True, False}  # both kinds of pick were seen


def _agent(expert_margin: float, margin: float = 0.8) -> DQNAgent:
    cfg = DQNConfig(hidden=(32,), batch=32, lr=3e-3, expert_margin=expert_margin, margin=margin)
    return DQNAgent(cfg, PLANS_DIM, N_TARGET_ACTIONS, seed=0, kind="targets", expert=lookahead_actions)


def _batch(rng: np.random.Generator, g: int = 32):
    obs = rng.uniform(0, 1, size=(g, PLANS_DIM)).astype(np.float32)
    obs[:, -PLANS_DIM:] *= rng.uniform(size=(g, PLANS_DIM)) < 0.3  # sparse, so some rows name no pick
    zeros = np.zeros(g, dtype=np.float32)
    mask = np.ones((g, N_TARGET_ACTIONS), dtype=bool)
    return obs, rng.integers(N_TARGET_ACTIONS, size=g), zeros, zeros, obs, mask


def test_the_margin_loss_makes_the_greedy_policy_the_experts():
    rng = np.random.default_rng(0)
    agent = _agent(expert_margin=1.0)
    batch = _batch(rng)
    expert = lookahead_actions(batch[0])
    assert len(set(expert.tolist())) > 2
    before = (agent.greedy(batch[0], batch[5]) == expert).mean()
    for _ in range(400):
        agent.update(*batch)
    assert (agent.greedy(batch[0], batch[5]) == expert).all() and before < 1.0
    with torch.no_grad():  # every other action ends at least (nearly) the margin below the expert's
        q = agent.policy(torch.from_numpy(batch[0])).numpy()
    gap = q[np.arange(len(q)), expert][:, None] - np.where(np.eye(N_TARGET_ACTIONS, dtype=bool)[expert], -np.inf, q)
    assert gap.min() > 0.5


def test_the_margin_loss_is_zero_once_the_expert_leads_by_the_margin():
    agent = _agent(expert_margin=1.0, margin=0.5)
    obs = _batch(np.random.default_rng(1))[0]
    agent.batch.fill(*_batch(np.random.default_rng(1)))
    expert = torch.from_numpy(lookahead_actions(obs))
    q = torch.zeros(len(obs), N_TARGET_ACTIONS)
    q[torch.arange(len(obs)), expert] = 0.5
    assert agent.margin_loss(q, agent.batch).item() == pytest.approx(0.0)
    q[torch.arange(len(obs)), expert] = 0.0
    assert agent.margin_loss(q, agent.batch).item() == pytest.approx(0.5)


def test_no_expert_no_margin_term():
    assert _agent(expert_margin=0.0).expert is None
