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
    return DQNAgent(cfg, PLANS_DIM, N_TARGET_ACTIONS, seed=0, kind="targets")


def _batch(rng: np.random.Generator, g: int = 32):
    """A minibatch of random plans features labelled with lookahead's pick read from them; every
    fourth row unlabelled (-1)."""
    obs = rng.uniform(0, 1, size=(g, PLANS_DIM)).astype(np.float32)
    obs *= rng.uniform(size=(g, PLANS_DIM)) < 0.3  # sparse, so some rows name no pick
    zeros = np.zeros(g, dtype=np.float32)
    mask = np.ones((g, N_TARGET_ACTIONS), dtype=bool)
    expert = lookahead_actions(obs)
    expert[::4] = -1
    return obs, rng.integers(N_TARGET_ACTIONS, size=g), zeros, zeros, obs, mask, expert


def test_the_margin_loss_makes_the_greedy_policy_the_experts():
    batch = _batch(np.random.default_rng(0))
    obs, mask, expert = batch[0], batch[5], batch[6]
    labelled = expert >= 0
    assert len(set(expert[labelled].tolist())) > 2
    agent = _agent(expert_margin=1.0)
    before = (agent.greedy(obs, mask) == expert)[labelled].mean()
    for _ in range(400):
        agent.update(*batch)
    assert (agent.greedy(obs, mask) == expert)[labelled].all() and before < 1.0
    with torch.no_grad():  # every other action ends (nearly) the margin below the expert's
        q = agent.policy(torch.from_numpy(obs[labelled])).numpy()
    e = expert[labelled]
    others = np.where(np.eye(N_TARGET_ACTIONS, dtype=bool)[e], -np.inf, q)
    assert (q[np.arange(len(q)), e][:, None] - others).min() > 0.5


def test_the_margin_loss_is_zero_once_the_expert_leads_by_the_margin_and_skips_unlabelled_rows():
    agent = _agent(expert_margin=1.0, margin=0.5)
    batch = _batch(np.random.default_rng(1))
    b = agent.batch.fill(*batch)
    expert = torch.from_numpy(batch[6])
    rows = torch.arange(len(expert))[expert >= 0]
    q = torch.zeros(len(expert), N_TARGET_ACTIONS)
    q[expert < 0] = 100.0 * torch.randn(int((expert < 0).sum()), N_TARGET_ACTIONS)  # unlabelled: ignored
    q[rows, expert[rows]] = 0.5
    assert agent.margin_loss(q, b).item() == pytest.approx(0.0)
    q[rows, expert[rows]] = 0.0
    assert agent.margin_loss(q, b).item() == pytest.approx(0.5)


@pytest.mark.parametrize("kind, encoding", [("moves", ""), ("targets", "plans-v2")])
def test_the_env_labels_every_state_with_lookaheads_action(kind, encoding):
    from planners.dqn.config import RunSpec
    from planners.dqn.train import make_env
    from simulator.moves import MOVE_ORDER

    spec = RunSpec(kind=kind, encoding=encoding, reward="efficiency", hover=None)
    env = make_env(spec, window_s=3600.0, expert=True)
    la = LookaheadPlanner()
    features, info = env.reset(seed=4)
    labelled = 0
    for _ in range(40):
        label = info["expert_action"]
        if kind == "moves":
            wanted = MOVE_ORDER.index(la.decide(env.obs).move)
            assert label in (wanted, -1) and (label == -1) == (not info["action_mask"][wanted])
        else:
            assert label == int(lookahead_actions(features[None])[0])
        labelled += label >= 0
        features, _, term, trunc, info = env.step(int(np.flatnonzero(info["action_mask"])[0]))
        if term or trunc:
            break
    assert labelled > 0
