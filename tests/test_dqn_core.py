"""Replay memory (random placement, CER), target-network copies, epsilon schedule, double DQN."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from planners.dqn.agent import DQNAgent, DQNConfig, epsilon
from planners.dqn.network import masked_argmax
from planners.dqn.replay import ReplayMemory

DIM, ACTIONS = 6, 3


def filled(capacity: int, n: int, seed: int = 0) -> ReplayMemory:
    m = ReplayMemory(capacity, DIM, ACTIONS, np.random.default_rng(seed))
    for i in range(n):
        m.add(np.full(DIM, i, np.float32), i % ACTIONS, float(i), 0.9, np.full(DIM, i + 1, np.float32),
              np.ones(ACTIONS, bool))
    return m


def test_newest_transition_is_in_every_minibatch():
    m = filled(50, 30)
    for i in range(200):
        m.add(np.full(DIM, 1000 + i, np.float32), 0, 1000.0 + i, 0.9, np.zeros(DIM, np.float32), np.ones(ACTIONS, bool))
        idx = m.sample_indices(8)
        assert m.ret[m.newest] == 1000.0 + i
        assert m.newest in idx
    # ... and the rest of the batch is drawn from the whole memory, not just recent entries.
    seen = set()
    for _ in range(300):
        seen.update(m.sample_indices(8).tolist())
    assert len(seen) > 40


def test_appends_until_full_then_overwrites_random_slots():
    m = filled(20, 20)
    assert len(m) == 20 and list(m.ret) == list(range(20))
    slots = []
    for i in range(200):
        slots.append(m.add(np.zeros(DIM, np.float32), 0, -1.0 - i, 0.9, np.zeros(DIM, np.float32), np.ones(ACTIONS, bool)))
    assert len(m) == 20
    # Random placement: not the FIFO order 0, 1, 2, ... and spread over the whole memory.
    assert slots[:20] != list(range(20))
    assert len(set(slots)) == 20
    # Every overwritten slot holds the transition written there last.
    last = {s: -1.0 - i for i, s in enumerate(slots)}
    for s, r in last.items():
        assert m.ret[s] == r


def test_replay_state_round_trip():
    m = filled(10, 25, seed=3)
    other = ReplayMemory(10, DIM, ACTIONS, np.random.default_rng(9))
    other.load_state(m.state())
    for f in ("obs", "action", "ret", "discount", "next_obs", "next_mask"):
        assert np.array_equal(getattr(m, f), getattr(other, f))
    assert (other.size, other.newest, other.added) == (m.size, m.newest, m.added)
    with pytest.raises(ValueError, match="shape"):
        ReplayMemory(10, DIM + 1, ACTIONS, np.random.default_rng(0)).load_state(m.state())


def test_target_network_is_copied_every_u_updates():
    cfg = DQNConfig(hidden=(16,), batch=4, target_every=5, lr=1e-2)
    agent = DQNAgent(cfg, DIM, ACTIONS, seed=1)
    rng = np.random.default_rng(0)
    batch = lambda: (rng.normal(size=(4, DIM)).astype(np.float32), rng.integers(ACTIONS, size=4),
                     rng.normal(size=4).astype(np.float32), np.full(4, 0.9, np.float32),
                     rng.normal(size=(4, DIM)).astype(np.float32), np.ones((4, ACTIONS), bool))
    same = lambda: all(torch.equal(a, b) for a, b in zip(agent.policy.state_dict().values(), agent.target.state_dict().values()))
    assert same()
    for u in range(1, 16):
        agent.update(*batch())
        assert same() == (u % 5 == 0), f"after update {u}"


def test_epsilon_decays_per_episode_and_stops_below_eps_expt():
    cfg = DQNConfig(eps_start=1.0, eps_decay=0.5, eps_expt=0.1)
    assert [epsilon(cfg, e) for e in range(5)] == [1.0, 0.5, 0.25, 0.125, 0.0]
    assert all(epsilon(cfg, e) == 0.0 for e in range(4, 50))


def test_acting_never_picks_a_masked_action():
    agent = DQNAgent(DQNConfig(hidden=(8,)), DIM, 5, seed=0)
    rng = np.random.default_rng(1)
    obs = rng.normal(size=(64, DIM)).astype(np.float32)
    for eps in (0.0, 0.5, 1.0):
        for _ in range(20):
            mask = rng.uniform(size=(64, 5)) < 0.4
            mask[np.arange(64), rng.integers(5, size=64)] = True
            actions = agent.act(obs, mask, eps, rng)
            assert mask[np.arange(64), actions].all()


def test_exploration_draws_the_open_actions_uniformly():
    from scipy import stats

    agent = DQNAgent(DQNConfig(hidden=(8,)), DIM, 5, seed=0)
    mask = np.zeros((6000, 5), dtype=bool)
    mask[:, [0, 2, 3]] = True
    mask[3000:, [1, 4]] = True  # the second half has all five open
    actions = agent.act(np.zeros((6000, DIM), dtype=np.float32), mask, 1.0, np.random.default_rng(4))
    first = np.bincount(actions[:3000], minlength=5)
    assert first[[1, 4]].sum() == 0
    assert stats.chisquare(first[[0, 2, 3]]).pvalue > 1e-4
    assert stats.chisquare(np.bincount(actions[3000:], minlength=5)).pvalue > 1e-4


def test_double_dqn_target_uses_policy_choice_valued_by_target():
    cfg = DQNConfig(hidden=(4,), batch=2, double=True, lr=0.0, target_every=10**6)
    agent = DQNAgent(cfg, DIM, ACTIONS, seed=0)
    with torch.no_grad():
        for p in agent.target.parameters():
            p.mul_(-1.0)  # make theta' disagree with theta
    nxt = np.random.default_rng(0).normal(size=(2, DIM)).astype(np.float32)
    mask = np.array([[True, False, True], [False, True, True]])
    with torch.no_grad():
        qp = agent.policy(torch.from_numpy(nxt))
        qt = agent.target(torch.from_numpy(nxt))
    pick = masked_argmax(qp, torch.from_numpy(mask))
    assert all(mask[i, int(pick[i])] for i in range(2))
    expected = qt.gather(1, pick[:, None]).squeeze(1)
    # With lr = 0 the loss is exactly the Huber loss against r + discount * Q'(s', argmax_a Q(s', a)).
    obs = np.zeros((2, DIM), np.float32)
    action = np.array([0, 1])
    ret = np.array([1.0, -1.0], np.float32)
    disc = np.array([0.5, 0.5], np.float32)
    with torch.no_grad():
        chosen = agent.policy(torch.from_numpy(obs)).gather(1, torch.from_numpy(action)[:, None]).squeeze(1)
    want = torch.nn.functional.huber_loss(chosen, torch.from_numpy(ret) + 0.5 * expected).item()
    assert agent.update(obs, action, ret, disc, nxt, mask) == pytest.approx(want, rel=1e-5)


def _random_batch(rng, g, dim=DIM, actions=5):
    mask = rng.uniform(size=(g, actions)) < 0.5
    mask[np.arange(g), rng.integers(actions, size=g)] = True
    return (rng.normal(size=(g, dim)).astype(np.float32), rng.integers(actions, size=g),
            (3 * rng.normal(size=g)).astype(np.float32), np.where(rng.uniform(size=g) < 0.2, 0.0, 0.9).astype(np.float32),
            rng.normal(size=(g, dim)).astype(np.float32), mask)


@pytest.mark.parametrize("double", [True, False])
@pytest.mark.parametrize("clip", [0.05, 100.0])  # the clip active on every update / never
def test_hand_written_update_matches_autograd(double, clip):
    """The plain-MLP update (no autograd) gives autograd's loss and parameters, with or without clipping."""
    cfg = DQNConfig(hidden=(32, 16), batch=16, double=double, grad_clip=clip, lr=1e-2, target_every=7)
    fast, ref = DQNAgent(cfg, DIM, 5, seed=4), DQNAgent(cfg, DIM, 5, seed=4)
    assert fast._manual
    rng = np.random.default_rng(2)
    for u in range(25):
        batch = _random_batch(rng, 16 if u % 5 else 9)  # a minibatch of another size reallocates the buffers
        lf, lr_ = fast.update(*batch), ref._autograd_update(*batch)
        assert lf == pytest.approx(lr_, rel=1e-5, abs=1e-6), f"update {u}"
    for a, b in zip(list(fast.policy.parameters()) + list(fast.target.parameters()),
                    list(ref.policy.parameters()) + list(ref.target.parameters())):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
    assert fast.updates == ref.updates == 25


def test_adam_step_is_the_optimizers_step_bit_for_bit():
    cfg = DQNConfig(hidden=(16, 8), batch=8)
    a, b = DQNAgent(cfg, DIM, 5, seed=0), DQNAgent(cfg, DIM, 5, seed=0)
    b._adam_step = b.optimizer.step  # the stock torch.optim.Adam(fused=True) step
    rng = np.random.default_rng(0)
    for _ in range(10):
        batch = _random_batch(rng, 8)
        assert a.update(*batch) == b.update(*batch)
    assert all(torch.equal(p, q) for p, q in zip(a.policy.parameters(), b.policy.parameters()))
    sa, sb = a.optimizer.state_dict()["state"], b.optimizer.state_dict()["state"]
    assert all(torch.equal(sa[i][k], sb[i][k]) for i in sa for k in ("step", "exp_avg", "exp_avg_sq"))
    assert float(sa[0]["step"]) == 10


def test_update_from_memory_equals_update_on_gathered_arrays():
    cfg = DQNConfig(hidden=(16,), batch=8, lr=1e-2)
    a, b = DQNAgent(cfg, DIM, ACTIONS, seed=3), DQNAgent(cfg, DIM, ACTIONS, seed=3)
    m = filled(40, 40)
    m.next_mask[::3, 1] = False
    rng = np.random.default_rng(5)
    for _ in range(6):
        i = rng.integers(40, size=8)
        assert a.update_from(m, i) == b.update(m.obs[i], m.action[i], m.ret[i], m.discount[i], m.next_obs[i], m.next_mask[i])
    assert all(torch.equal(p, q) for p, q in zip(a.policy.parameters(), b.policy.parameters()))


@pytest.mark.parametrize("dueling", [False, True])
def test_greedy_is_the_masked_argmax_of_the_policy_network(dueling):
    agent = DQNAgent(DQNConfig(hidden=(16, 8), dueling=dueling), DIM, 5, seed=1)
    assert agent._manual is not dueling
    obs, _, _, _, _, mask = _random_batch(np.random.default_rng(3), 32)
    with torch.no_grad():
        want = masked_argmax(agent.policy(torch.from_numpy(obs)), torch.from_numpy(mask)).numpy()
    assert (agent.greedy(obs, mask) == want).all()
    if dueling:  # the autograd path still learns
        agent = DQNAgent(DQNConfig(hidden=(16, 8), dueling=True, batch=8), DIM, ACTIONS, seed=1)
        before = [p.clone() for p in agent.policy.parameters()]
        agent.update_from(filled(20, 20), np.arange(8))
        assert any(not torch.equal(p, q) for p, q in zip(before, agent.policy.parameters()))


def test_autograd_update_on_a_hand_written_agent_keeps_its_gradient_buffer():
    cfg = DQNConfig(hidden=(16,), batch=8, lr=1e-2, grad_clip=0.01)
    a, b = DQNAgent(cfg, DIM, 5, seed=2), DQNAgent(cfg, DIM, 5, seed=2)
    rng = np.random.default_rng(7)
    batches = [_random_batch(rng, 8) for _ in range(3)]
    a._autograd_update(*batches[0])
    b._autograd_update(*batches[0])
    flat = a._grad_flat
    assert all(p.grad.data_ptr() >= flat.data_ptr() and p.grad._base is flat for p in a.policy.parameters())
    for batch in batches[1:]:
        assert a.update(*batch) == pytest.approx(b._autograd_update(*batch), rel=1e-5)
    for p, q in zip(a.policy.parameters(), b.policy.parameters()):
        torch.testing.assert_close(p, q, rtol=1e-4, atol=1e-5)


def test_an_update_leaves_denormal_arithmetic_on():
    """The Adam kernel runs with denormals flushed; the rest of the process must not."""
    agent = DQNAgent(DQNConfig(hidden=(16,), batch=8), DIM, ACTIONS, seed=0)
    m = filled(20, 20)
    for _ in range(3):
        agent.update_from(m, np.arange(8))
    tiny = torch.tensor([1e-40], dtype=torch.float32)
    assert (tiny * 1.0).item() != 0.0
    assert np.float32(1e-40) * np.float32(1.0) != 0.0
