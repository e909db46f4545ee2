"""Adam on the flat parameter runs (planners/dqn/flat_params.py) is Adam on the layers, bit for bit."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from planners.dqn.agent import DQNAgent, DQNConfig
from planners.dqn import flat_params
from planners.dqn.flat_params import ALIGN, adam_step, runs_of
from planners.dqn.map_encoding import MAP_DIM
from planners.dqn.replay import ReplayMemory


@pytest.fixture(autouse=True)
def _threads():
    """Agents set torch's thread count process-wide; later tests in this worker get theirs back."""
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


def _memory(dim: int, actions: int, n: int = 300) -> ReplayMemory:
    rng = np.random.default_rng(3)
    m = ReplayMemory(n, dim, actions, rng)
    for _ in range(n):
        mask = rng.uniform(size=actions) < 0.6
        mask[rng.integers(actions)] = True
        m.add(rng.normal(size=dim).astype(np.float32), int(rng.integers(actions)), float(rng.normal()),
              0.9, rng.normal(size=dim).astype(np.float32), mask)
    return m


def _per_layer(agent: DQNAgent) -> DQNAgent:
    """The agent stepped as before the runs: one Adam tensor per layer (the layers' own views)."""
    agent.optimizer = torch.optim.Adam(agent.params, lr=agent.cfg.lr, fused=True)
    return agent


def test_runs_end_after_every_unaligned_layer():
    assert runs_of([ALIGN * 3, ALIGN, 5 * ALIGN, 5]) == [(0, 4)]
    assert runs_of([ALIGN * 4, 256, ALIGN, 1, ALIGN * 20, 5]) == [(0, 4), (4, 6)]
    assert runs_of([7, 7, ALIGN]) == [(0, 1), (1, 2), (2, 3)]


@pytest.mark.parametrize(("kind", "dim", "actions", "dueling", "threads"), [
    ("moves", 116, 5, False, 1),  # the shipped models' shape of network
    ("moves", 77, 9, True, 2),  # a one-element value bias between two runs, and two threads
    ("map-moves", MAP_DIM, 5, False, 1),  # convolutions: biases of 8 and 16
    ("moves", 13, 3, True, 1),  # differs if every layer were joined into one run (checked)
])
def test_adam_on_runs_gives_the_per_layer_numbers(kind, dim, actions, dueling, threads):
    cfg = DQNConfig(hidden=(64, 48), batch=32, lr=3e-3, dueling=dueling, threads=threads, target_every=9,
                    grad_clip=0.5)
    ours, ref = DQNAgent(cfg, dim, actions, seed=5, kind=kind), _per_layer(DQNAgent(cfg, dim, actions, seed=5, kind=kind))
    assert len(ours.optimizer.param_groups[0]["params"]) < len(ours.params)
    m = _memory(dim, actions)
    rng = np.random.default_rng(0)
    for _ in range(40):
        i = rng.integers(len(m), size=cfg.batch)
        m.target_key[:] = -1  # each agent computes its own target values
        loss = ours.update_from(m, i)
        m.target_key[:] = -1
        assert loss == ref.update_from(m, i)
    for a, b in zip(ours.policy.state_dict().values(), ref.policy.state_dict().values()):
        assert torch.equal(a, b)
    want = ref.optimizer.state_dict()
    got = ours.optimizer_state()
    assert got["param_groups"] == want["param_groups"]
    assert got["state"].keys() == want["state"].keys()
    for k, st in want["state"].items():
        for name, v in st.items():
            assert torch.equal(got["state"][k][name], v), (k, name)


def test_a_saved_layer_state_resumes_the_same_updates():
    cfg = DQNConfig(hidden=(64, 64), batch=16, lr=1e-2, dueling=True)
    a, b = DQNAgent(cfg, 12, 4, seed=1), DQNAgent(cfg, 12, 4, seed=1)
    m = _memory(12, 4)
    for u in range(5):
        a.update_from(m, np.arange(16) + u)
    b.policy.load_state_dict(a.policy.state_dict())
    b.target.load_state_dict(a.target.state_dict())
    b.target_changed()
    b.load_optimizer_state(a.optimizer_state())
    b.updates = a.updates
    for u in range(5, 12):
        assert a.update_from(m, np.arange(16) + u) == b.update_from(m, np.arange(16) + u)
    assert all(torch.equal(p, q) for p, q in zip(a.policy.parameters(), b.policy.parameters()))
    assert all(p.grad._base is b.grads for p in b.params)  # still views of the flat buffers


def test_a_state_of_other_shapes_is_refused():
    agent = DQNAgent(DQNConfig(hidden=(64,), batch=8), 6, 3, seed=0)
    agent.update_from(_memory(6, 3), np.arange(8))
    state = agent.optimizer_state()
    state["state"][0]["exp_avg"] = torch.zeros(64, 7)
    with pytest.raises(ValueError, match=r"optimizer state 0.exp_avg: shape \(64, 7\), the layer is \(64, 6\)"):
        agent.load_optimizer_state(state)


def test_a_state_missing_some_layers_of_a_run_is_refused():
    agent = DQNAgent(DQNConfig(hidden=(64,), batch=8), 6, 3, seed=0)
    agent.update_from(_memory(6, 3), np.arange(8))
    state = agent.optimizer_state()
    del state["state"][1]
    with pytest.raises(ValueError, match="only some of layers"):
        agent.load_optimizer_state(state)


@pytest.mark.parametrize("fused", [True, False])
def test_adam_step_is_optimizer_step_bit_for_bit(fused):
    """``adam_step`` (the functional form, the optimizer's own state) takes exactly ``step()``'s step:
    the first (state created), later ones, after a reload into new state tensors, and after a
    change of the learning rate."""
    torch.manual_seed(0)
    ours, ref = torch.nn.Linear(64, 8), torch.nn.Linear(64, 8)
    ref.load_state_dict(ours.state_dict())
    opt_ours = torch.optim.Adam(ours.parameters(), lr=1e-2, weight_decay=1e-3, fused=fused)
    opt_ref = torch.optim.Adam(ref.parameters(), lr=1e-2, weight_decay=1e-3, fused=fused)
    x = torch.randn(32, 64)
    for step in range(12):
        for net, opt in ((ours, opt_ours), (ref, opt_ref)):
            opt.zero_grad()
            net(x).square().mean().backward()
        adam_step(opt_ours)
        opt_ref.step()
        if step == 5:
            before = [opt_ours.state[p]["exp_avg"] for p in ours.parameters()]
            opt_ours.load_state_dict(copy.deepcopy(opt_ours.state_dict()))
            assert all(opt_ours.state[p]["exp_avg"] is not b for p, b in zip(ours.parameters(), before))
        if step == 8:
            for opt in (opt_ours, opt_ref):
                opt.param_groups[0]["lr"] = 3e-3
        for a, b in zip(ours.parameters(), ref.parameters()):
            assert torch.equal(a, b), step
    for p, q in zip(ours.parameters(), ref.parameters()):
        for name in ("exp_avg", "exp_avg_sq", "step"):
            assert torch.equal(opt_ours.state[p][name], opt_ref.state[q][name])


def test_adam_step_goes_through_step_where_the_shortcut_does_not_apply(monkeypatch):
    """The first step, amsgrad, a missing gradient, and an option this torch's functional form
    lacks are left to ``step()`` itself."""
    net = torch.nn.Linear(8, 2)
    net(torch.randn(4, 8)).sum().backward()
    cases = [torch.optim.Adam(net.parameters()),  # no state yet
             torch.optim.Adam(net.parameters(), amsgrad=True),
             torch.optim.Adam(net.parameters(), decoupled_weight_decay=True)]
    monkeypatch.setattr(flat_params, "_DECOUPLED_ARG", False)  # as on a torch without that argument
    for opt in cases:
        opt.step()  # the state is made
    cases[0] = torch.optim.Adam(net.parameters())
    for opt in cases:
        calls = []
        step = opt.step
        opt.step = lambda: calls.append(1) or step()
        adam_step(opt)
        assert calls == [1]
    opt = torch.optim.Adam(net.parameters())
    opt.step()
    net.bias.grad = None
    assert not flat_params._takes_shortcut(opt)
