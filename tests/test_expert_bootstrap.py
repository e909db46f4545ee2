"""Evaluating lookahead and acting on it (docs/dqn.md, "Evaluating lookahead, then acting on it"): the TD target
bootstraps on the expert's next action, training can act as the expert, and acting keeps the
expert's action unless another one's Q is more than ``deviate_margin`` above it."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from planners.dqn.agent import DQNAgent
from planners.dqn.config import DQNConfig
from planners.dqn.encoding import N_TARGET_ACTIONS
from planners.dqn.encoding_plans import PLANS_DIM, lookahead_actions
from planners.dqn.q_layers import keep_expert
from planners.dqn.replay import ReplayMemory


def _agent(**cfg) -> DQNAgent:
    return DQNAgent(DQNConfig(hidden=(16,), batch=8, **cfg), PLANS_DIM, N_TARGET_ACTIONS, seed=0, kind="targets")


def _batch(rng: np.random.Generator, g: int = 8):
    obs = rng.uniform(0, 1, size=(g, PLANS_DIM)).astype(np.float32)
    nxt = rng.uniform(0, 1, size=(g, PLANS_DIM)).astype(np.float32)
    mask = rng.uniform(size=(g, N_TARGET_ACTIONS)) < 0.7
    mask[:, 0] = True
    ret = rng.normal(size=g).astype(np.float32)
    discount = np.full(g, 0.9, dtype=np.float32)
    next_expert = np.array([int(rng.choice(np.flatnonzero(m))) for m in mask])
    next_expert[::3] = -1  # unlabelled rows bootstrap on the best action, as Q-learning does
    return obs, rng.integers(N_TARGET_ACTIONS, size=g), ret, discount, nxt, mask, np.full(g, -1), next_expert


@pytest.mark.parametrize("bootstrap", ["max", "expert"])
def test_the_td_target_bootstraps_on_the_experts_next_action_where_it_is_known(bootstrap):
    agent = _agent(bootstrap=bootstrap)
    obs, _, ret, discount, nxt, mask, _, next_expert = batch = _batch(np.random.default_rng(3))
    target = agent.td_target(agent.batch.fill(*batch)).numpy()[:, 0]
    with torch.no_grad():
        q_t = agent.target(torch.from_numpy(nxt)).numpy()
        q_p = agent.policy(torch.from_numpy(nxt)).numpy()
    double = np.where(mask, q_p, -np.inf).argmax(axis=1)  # double DQN's choice
    chosen = np.where(next_expert >= 0, next_expert, double) if bootstrap == "expert" else double
    assert np.allclose(target, ret + discount * q_t[np.arange(len(ret)), chosen], atol=1e-6)
    if bootstrap == "expert":  # the expert's action is not the argmax on some labelled row: the rule matters
        assert (chosen != double)[next_expert >= 0].any()


def test_an_expert_bootstrap_with_every_row_labelled_and_a_closed_label():
    """Training's usual case (every next state labelled: no argmax is computed) and a label the next
    state's mask closes (it falls back to the argmax)."""
    agent = _agent(bootstrap="expert")
    obs, action, ret, discount, nxt, mask, expert, next_expert = _batch(np.random.default_rng(5))
    labels = np.array([int(np.flatnonzero(m)[-1]) for m in mask])
    with torch.no_grad():
        q_t = agent.target(torch.from_numpy(nxt)).numpy()
        q_p = agent.policy(torch.from_numpy(nxt)).numpy()
    rows = np.arange(len(ret))
    target = agent.td_target(agent.batch.fill(obs, action, ret, discount, nxt, mask, expert, labels)).numpy()[:, 0]
    assert np.allclose(target, ret + discount * q_t[rows, labels], atol=1e-6)
    closed = labels.copy()
    shut = np.array([int(np.flatnonzero(~m)[0]) if (~m).any() else -1 for m in mask])
    closed[1] = shut[1] if shut[1] >= 0 else closed[1]
    assert shut[1] >= 0  # the draw closes some action of row 1
    target = agent.td_target(agent.batch.fill(obs, action, ret, discount, nxt, mask, expert, closed)).numpy()[:, 0]
    best_open = np.where(mask, q_p, -np.inf).argmax(axis=1)
    assert target[1] == pytest.approx(ret[1] + discount[1] * q_t[1, best_open[1]], abs=1e-6)
    assert np.allclose(np.delete(target, 1), np.delete(ret + discount * q_t[rows, labels], 1), atol=1e-6)


def test_an_expert_bootstrap_learns_the_experts_value_not_the_best():
    """Two states: in s0 action 0 gives 1 and goes to s1; in s1 the expert takes action 1 (reward 0,
    terminal) though action 0 would give 10. Q(s0, 0) converges to 1 + 0.9 * Q(s1, 1) = 1 under the
    expert bootstrap, to 1 + 0.9 * 10 = 10 under Q-learning's max."""
    s0, s1 = np.zeros(PLANS_DIM, np.float32), np.zeros(PLANS_DIM, np.float32)
    s0[0], s1[1] = 1.0, 1.0
    mask = np.zeros(N_TARGET_ACTIONS, dtype=bool)
    mask[:2] = True
    rows = [(s0, 0, 1.0, 0.9, s1, 0, 1), (s1, 0, 10.0, 0.0, s0, 1, -1), (s1, 1, 0.0, 0.0, s0, 1, -1)]
    batch = [np.array(col) for col in zip(*rows)]
    batch.insert(5, np.stack([mask] * 3))
    obs, action, ret, discount, nxt, m, expert, next_expert = batch
    for bootstrap, wanted in (("expert", 1.0), ("max", 10.0)):
        agent = _agent(bootstrap=bootstrap, lr=1e-2, target_every=20, huber_delta=100.0)
        for _ in range(1500):
            agent.update(obs, action, ret.astype(np.float32), discount.astype(np.float32), nxt, m, expert, next_expert)
        with torch.no_grad():
            q = agent.policy(torch.from_numpy(np.stack([s0])))[0, 0].item()
        assert q == pytest.approx(wanted, abs=0.2), bootstrap


def test_acting_as_the_expert_takes_its_action_unless_exploring():
    agent = _agent()
    rng = np.random.default_rng(0)
    obs = rng.uniform(size=(64, PLANS_DIM)).astype(np.float32)
    mask = np.ones((64, N_TARGET_ACTIONS), dtype=bool)
    base = rng.integers(N_TARGET_ACTIONS, size=64)
    base[:8] = -1  # no label: the greedy action
    assert np.array_equal(agent.act(obs, mask, 0.0, rng, base)[8:], base[8:])
    assert np.array_equal(agent.act(obs, mask, 0.0, rng, base)[:8], agent.greedy(obs[:8], mask[:8]))
    explored = agent.act(obs, mask, 0.5, np.random.default_rng(1), base)
    assert 0 < (explored[8:] != base[8:]).sum() < 56


def test_keep_expert_leaves_the_expert_only_for_a_clearly_better_open_action():
    q = np.array([[1.0, 1.3, -np.inf], [1.0, 2.0, 0.0], [0.0, 5.0, 1.0], [3.0, 1.0, 2.0]])
    expert = np.array([0, 0, 2, -1])
    assert keep_expert(q, expert, None).tolist() == [1, 1, 1, 0]  # the plain argmax
    assert keep_expert(q, expert, 0.5).tolist() == [0, 1, 1, 0]  # 0.3 is within the margin, 1.0 is not
    assert keep_expert(q, expert, 10.0).tolist() == [0, 0, 2, 0]  # the expert's, and the argmax without one
    closed = np.array([[1.0, -np.inf]])
    assert keep_expert(closed, np.array([1]), 10.0).tolist() == [0]  # a closed expert action is never taken


def test_the_replay_memory_keeps_the_next_experts_action_and_loads_old_memories():
    mem = ReplayMemory(4, 3, 2, np.random.default_rng(0))
    mem.add(np.ones(3), 1, 0.5, 0.9, np.zeros(3), np.array([True, False]), 1, 0)
    assert mem.next_expert[0] == 0 and mem.expert[0] == 1
    old = mem.state()
    del old["next_expert"], old["expert"]
    fresh = ReplayMemory(4, 3, 2, np.random.default_rng(0))
    fresh.load_state(old)
    assert fresh.next_expert[0] == -1 and fresh.expert[0] == -1 and len(fresh) == 1


def test_a_model_with_a_large_deviate_margin_acts_as_lookaheads_pick(tmp_path):
    """The shipped dqn-target with deviate_margin 100 picks lookahead's action on every decision."""
    from planners.dqn.encodings import target_encoding
    from planners.dqn.planner import MODELS, DQNTargetPlanner
    from planners.dqn.worlds import random_world
    from simulator.model import Simulation

    for suffix in (".safetensors", ".json"):
        shutil.copy(MODELS / f"target{suffix}", tmp_path / f"m{suffix}")
    meta = json.loads((tmp_path / "m.json").read_text())
    meta["config"]["deviate_margin"] = 100.0
    (tmp_path / "m.json").write_text(json.dumps(meta))
    planner = DQNTargetPlanner(model=tmp_path / "m")
    enc = target_encoding(planner.meta["encoding_version"])
    sim = Simulation(random_world(np.random.default_rng(7), hover=None))
    obs, picks = sim.begin(), 0
    while obs is not None and picks < 40:
        features, mask, _ = enc.encode(obs)
        assert planner._best(features[None], mask[None])[0] == lookahead_actions(features[None])[0]
        picks += 1
        obs = sim.step(planner.decide(obs).move)
    assert picks == 40
    from planners.dqn.checkpoint import CheckpointError

    for bad in (-1, True, "0.5"):
        meta["config"]["deviate_margin"] = bad
        (tmp_path / "m.json").write_text(json.dumps(meta))
        with pytest.raises(CheckpointError, match="deviate_margin"):
            DQNTargetPlanner(model=tmp_path / "m")


def test_a_deviate_margin_needs_an_encoding_that_carries_lookaheads_action(tmp_path):
    from planners.dqn.checkpoint import CheckpointError
    from planners.dqn.planner import MODELS, DQNPlanner

    for suffix in (".safetensors", ".json"):
        shutil.copy(MODELS / f"moves-v1{suffix}", tmp_path / f"m{suffix}")
    meta = json.loads((tmp_path / "m.json").read_text())
    meta.setdefault("config", {})["deviate_margin"] = 0.5
    (tmp_path / "m.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="deviate_margin needs an encoding"):
        DQNPlanner(model=tmp_path / "m")


def test_a_run_acting_as_the_expert_stores_its_actions_and_the_next_labels(tmp_path):
    """With epsilon 0, every stored action is the state's expert label, and each transition's
    next label is the label of the next transition's state (one env, one-step returns)."""
    from planners.dqn.config import RunSpec
    from planners.dqn.train import Trainer

    spec = RunSpec(kind="targets", encoding="plans-v2", reward="relative", hover=None, steps=60, seed=3,
                   eval_every=10**6, checkpoint_every=10**6, window_s=3600.0)
    cfg = DQNConfig(hidden=(16,), batch=8, envs=1, n_step=1, learning_starts=20, eps_start=0.0,
                    bootstrap="expert", behaviour="expert")
    t = Trainer(spec, cfg, tmp_path / "run", ["test"])
    t.run()
    m = t.memory
    n = len(m)
    labelled = m.expert[:n] >= 0
    assert labelled.mean() > 0.9 and np.array_equal(m.action[:n][labelled], m.expert[:n][labelled])
    # where the next transition starts in the state this one ended in (not across a new episode)
    going_on = (m.next_obs[: n - 1] == m.obs[1:n]).all(axis=1)
    assert going_on.mean() > 0.8
    assert np.array_equal(m.next_expert[: n - 1][going_on], m.expert[1:n][going_on])
