"""Replay memory (random placement, CER), target-network copies, epsilon schedule, double DQN."""

from __future__ import annotations

import copy
import itertools

import numpy as np
import pytest
import torch

from planners.dqn.agent import MIN_ROWS, DQNAgent, DQNConfig, _padded, epsilon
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


def _reference_update(policy, target, optimizer, cfg, batch) -> float:
    """The textbook update: autograd, clip_grad_norm_ and the stock optimizer step."""
    obs, action, ret, discount, next_obs, next_mask = (torch.from_numpy(np.asarray(a)) for a in batch)
    with torch.no_grad():
        q_next_target = target(next_obs)
        chooser = policy(next_obs) if cfg.double else q_next_target
        best = masked_argmax(chooser, next_mask)
        y = ret + discount * q_next_target.gather(1, best[:, None]).squeeze(1)
    chosen = policy(obs).gather(1, action[:, None]).squeeze(1)
    loss = torch.nn.functional.huber_loss(chosen, y, delta=cfg.huber_delta)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.grad_clip)
    optimizer.step()
    return loss.item()


@pytest.mark.parametrize("double", [True, False])
@pytest.mark.parametrize("clip", [0.05, 100.0])  # the clip active on every update / never
def test_update_is_the_textbook_dqn_update(double, clip):
    """The agent's update (flat gradient buffer, TD target in NumPy) gives the loss and parameters of
    a plain autograd + clip_grad_norm_ + Adam update, with or without clipping, target copies included."""
    cfg = DQNConfig(hidden=(32, 16), batch=16, double=double, grad_clip=clip, lr=1e-2, target_every=7)
    agent = DQNAgent(cfg, DIM, 5, seed=4)
    policy, target = copy.deepcopy(agent.policy), copy.deepcopy(agent.target)
    for p in policy.parameters():
        p.grad = None
    optimizer = torch.optim.Adam(policy.parameters(), lr=cfg.lr)
    rng = np.random.default_rng(2)
    for u in range(1, 26):
        batch = _random_batch(rng, 16 if u % 5 else 9)  # a minibatch of another size reallocates the buffers
        got, want = agent.update(*batch), _reference_update(policy, target, optimizer, cfg, batch)
        assert got == pytest.approx(want, rel=1e-5, abs=1e-6), f"update {u}"
        if u % cfg.target_every == 0:
            target.load_state_dict(policy.state_dict())
    for a, b in zip(list(agent.policy.parameters()) + list(agent.target.parameters()),
                    list(policy.parameters()) + list(target.parameters())):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
    assert agent.updates == 25
    assert all(float(st["step"]) == 25 for st in agent.optimizer.state.values())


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


@pytest.mark.parametrize("double", [True, False])
@pytest.mark.parametrize("batch, hidden", [(64, (256, 256)), (128, (256, 256)), (8, (16,))])
def test_cached_target_values_change_no_number(double, batch, hidden):
    """Learning from the memory (Q(s', .; theta') cached between target copies, only the stale
    rows computed) gives bit for bit the losses and weights of computing every minibatch's
    Q(s', .; theta') whole, across target copies, overwritten slots and repeated indices."""
    dim, actions = 40, 5
    cfg = DQNConfig(hidden=hidden, batch=batch, lr=1e-3, double=double, target_every=7)
    cached, whole = DQNAgent(cfg, dim, actions, seed=4), DQNAgent(cfg, dim, actions, seed=4)
    rng = np.random.default_rng(9)
    m = ReplayMemory(300, dim, actions, np.random.default_rng(1))
    for _ in range(300):
        m.add(*(a[0] for a in _random_batch(rng, 1, dim, actions)))
    computed = 0
    for step in range(40):
        for _ in range(int(rng.integers(0, 4))):  # overwrites random slots
            m.add(*(a[0] for a in _random_batch(rng, 1, dim, actions)))
        i = m.sample_indices(batch) if step % 5 else np.repeat(m.sample_indices(2), batch // 2)
        computed += int((m.target_key[i] != cached.target_key).sum())
        assert cached.update_from(m, i) == whole.update(m.obs[i], m.action[i], m.ret[i], m.discount[i],
                                                        m.next_obs[i], m.next_mask[i], m.expert[i])
    assert computed < 40 * batch  # the cache did serve rows
    for p, q in zip(list(cached.policy.parameters()) + list(cached.target.parameters()),
                    list(whole.policy.parameters()) + list(whole.target.parameters())):
        assert torch.equal(p, q)


def test_the_target_cache_is_used_on_one_thread_only():
    """With more threads a product's rows depend on the row count: every minibatch is computed whole."""
    before = torch.get_num_threads()
    try:
        agent = DQNAgent(DQNConfig(hidden=(16,), batch=8, threads=2), DIM, ACTIONS, seed=0)
        m = filled(20, 20)
        agent.update_from(m, np.arange(8))
        assert (m.target_key == -1).all()
    finally:
        torch.set_num_threads(before)


def test_target_cache_is_cleared_by_a_copy_a_write_and_a_load():
    agent = DQNAgent(DQNConfig(hidden=(16,), batch=8, target_every=1000), DIM, ACTIONS, seed=0)
    m = filled(20, 20)
    agent.update_from(m, np.arange(8))
    assert (m.target_key[:8] == agent.target_key).all() and (m.target_key[8:] == -1).all()
    key = agent.target_key
    agent.sync_target()
    assert agent.target_key != key and not (m.target_key == agent.target_key).any()
    agent.update_from(m, np.arange(8))
    slot = m.add(np.zeros(DIM, np.float32), 0, 0.0, 0.9, np.zeros(DIM, np.float32), np.ones(ACTIONS, bool))
    assert m.target_key[slot] == -1
    m.load_state(m.state())
    assert (m.target_key == -1).all()


@pytest.mark.parametrize("dueling", [False, True])
def test_greedy_is_the_masked_argmax_of_the_policy_network(dueling):
    agent = DQNAgent(DQNConfig(hidden=(16, 8), dueling=dueling), DIM, 5, seed=1)
    obs, _, _, _, _, mask = _random_batch(np.random.default_rng(3), 32)
    with torch.no_grad():
        want = masked_argmax(agent.policy(torch.from_numpy(obs)), torch.from_numpy(mask)).numpy()
    assert (agent.greedy(obs, mask) == want).all()
    assert (agent.policy.greedy_actions(obs, mask) == want).all()
    agent = DQNAgent(DQNConfig(hidden=(16, 8), dueling=dueling, batch=8), DIM, ACTIONS, seed=1)
    before = [p.clone() for p in agent.policy.parameters()]
    agent.update_from(filled(20, 20), np.arange(8))  # both heads learn through the same update
    assert all(not torch.equal(p, q) for p, q in zip(before, agent.policy.parameters()))


def test_forward_is_the_layers_of_the_saved_module():
    """The one forward pass computes what the stored layers (body.*, head.*) compute as modules."""
    from planners.dqn.network import QNetwork

    net = QNetwork(DIM, 5, (16, 8))
    assert list(net.state_dict()) == ["body.0.weight", "body.0.bias", "body.2.weight", "body.2.bias",
                                      "head.weight", "head.bias"]
    x = torch.randn(9, DIM)
    with torch.no_grad():
        assert torch.equal(net(x), net.head(net.body(x)))


def test_gradients_stay_views_of_the_flat_buffer():
    """Backward accumulates into the flat buffer (so zeroing and clipping it covers every parameter),
    also after the optimizer state is replaced, as on resume."""
    cfg = DQNConfig(hidden=(16,), batch=8, lr=1e-2, grad_clip=0.01)
    agent = DQNAgent(cfg, DIM, 5, seed=2)
    m = ReplayMemory(30, DIM, 5, np.random.default_rng(0))
    rng = np.random.default_rng(7)
    for _ in range(30):
        m.add(*(a[0] for a in _random_batch(rng, 1)))
    agent.update_from(m, np.arange(8))
    agent.optimizer.load_state_dict(agent.optimizer.state_dict())
    agent.update_from(m, np.arange(8, 16))
    flat = agent.grads
    assert all(p.grad._base is flat for p in agent.policy.parameters())
    assert float(torch.linalg.vector_norm(flat)) == pytest.approx(cfg.grad_clip, rel=1e-4)  # clipped


def test_an_update_leaves_denormal_arithmetic_on():
    """No floating-point mode is changed by training: denormals stay denormals."""
    agent = DQNAgent(DQNConfig(hidden=(16,), batch=8), DIM, ACTIONS, seed=0)
    m = filled(20, 20)
    for _ in range(3):
        agent.update_from(m, np.arange(8))
    tiny = torch.tensor([1e-40], dtype=torch.float32)
    assert (tiny * 1.0).item() != 0.0
    assert np.float32(1e-40) * np.float32(1.0) != 0.0


def test_every_default_has_one_source():
    """The train command's options, the envs' reward defaults and the dataclasses agree; the
    learner defaults are those the shipped models were trained with."""
    import inspect
    import json
    from pathlib import Path

    from planners.dqn.config import RunSpec
    from planners.dqn.env import CollectorSimEnv
    from simulator.app.train_cli import train

    cfg, run = DQNConfig(), RunSpec()
    options = {name: p.default.default for name, p in inspect.signature(train).parameters.items()
               if hasattr(p.default, "default")}
    for name in ("envs", "dueling", "double", "n_step", "batch", "memory", "target_every", "train_every", "lr",
                 "gamma", "eps_decay", "eps_expt", "learning_starts"):
        assert options[name] == getattr(cfg, name), name
    assert options["hidden"] == ",".join(map(str, cfg.hidden))
    for name in ("seed", "random_worlds", "end_window_p", "energy_price", "drop_penalty", "slot_gamma", "eval_every",
                 "checkpoint_every"):
        assert options[name] == getattr(run, name), name
    assert options["window_h"] * 3600.0 == run.window_s and options["steps"] is None
    assert options["eval_seeds"] == ",".join(map(str, run.eval_seeds))
    env = inspect.signature(CollectorSimEnv.__init__).parameters
    for name in ("end_window_p", "energy_price", "drop_penalty", "world_episodes"):
        assert env[name].default == getattr(run, name), name
    for name in ("expert_margin", "margin", "eps_start"):
        assert options[name] == getattr(cfg, name), name
    # the target model was trained on the defaults but for the options its command names; a field
    # newer than the model is absent from its record and its default is the behaviour from before
    shipped = json.loads((Path(__file__).parents[1] / "planners/dqn/models/target.json").read_text())
    for key, value in cfg.to_json().items():
        if key in shipped["config"] and shipped["config"][key] != value:
            assert "--" + key.replace("_", "-") in shipped["command"], key


def test_adam_moments_never_become_denormal():
    """A feature that stops varying leaves its weights' first moments decaying by beta1 per update;
    they are zeroed below 1e-30, before they reach the (slow) float32 denormals."""
    agent = DQNAgent(DQNConfig(hidden=(8,), batch=8, lr=1e-2), DIM, ACTIONS, seed=0)
    rng = np.random.default_rng(1)
    for u in range(980):
        obs, action, ret, disc, nxt, mask = _random_batch(rng, 8, actions=ACTIONS)
        if u >= 100:  # feature 0 is 0 from now on: its column of the first layer gets no gradient
            obs[:, 0] = 0.0
        agent.update(obs, action, ret, disc, nxt, mask)
    first = agent.optimizer_state()["state"][0]["exp_avg"][:, 0]
    assert bool((first == 0).all())  # decayed and flushed (without the flush: denormals here)
    for state in agent.optimizer.state.values():
        for m in (state["exp_avg"], state["exp_avg_sq"]):
            assert not bool(((m != 0) & (m.abs() < 1.1754944e-38)).any())


def test_padded_rows_are_the_lowest_rows_not_stale():
    """Fewer than MIN_ROWS stale rows are computed with the lowest other rows of the minibatch."""
    for n in range(1, 10):
        for size in range(1, MIN_ROWS):
            for rows in itertools.combinations(range(n), size):
                got = _padded(np.array(rows[::-1]), n)
                if n <= MIN_ROWS:
                    assert got.tolist() == list(range(n))
                else:
                    others = [i for i in range(n) if i not in rows][: MIN_ROWS - size]
                    assert got.tolist() == [*rows[::-1], *others]
