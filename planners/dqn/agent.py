"""The DQN learner (the paper's Algorithm 1): policy network theta, target network theta' (copied
every U gradient updates), Adam, Huber loss on the TD error, gradient-norm clipping; double-DQN
targets (default) and action masks (acting and the target's argmax only among open actions).

One update, on a minibatch of G transitions (s, a, R, discount, s', open actions of s'), where R
is the n-step (or macro) return and discount gamma^n, 0 at a terminal:

    T = R + discount * Q(s', a*; theta'),  a* = argmax over open a of Q(s', a; theta)  (double DQN)
                                            a* = argmax over open a of Q(s', a; theta') (plain DQN)
                                            a* = the expert's action in s'  (``bootstrap="expert"``)
    loss = mean Huber(Q(s, a; theta) - T),  theta <- Adam(clip(grad loss))

With ``expert_margin`` lambda_E > 0 the loss gains DQfD's large-margin term (Hester et al. 2018,
"Deep Q-learning from Demonstrations") on the sampled transitions that carry the expert's action
a_E in s (the env labels every state it visits, so that is all of them, not a demonstration set):

    lambda_E * mean over labelled rows of ( max_a [Q(s, a; theta) + l(a_E, a)] - Q(s, a_E; theta) ),
    l = margin for a != a_E, 0 for a_E

so the greedy policy starts as the expert's and leaves it only where the TD error says another
action is worth more than the margin.

With ``bootstrap="expert"`` the target takes the expert's (lookahead's) action in s' where the
transition carries it, so Q estimates Q^E(s, a): take a, then follow the expert. That is policy
evaluation, off-policy but with no importance weights for one-step returns (the expert is
deterministic), and with no max in the target it has none of Q-learning's overestimation. Acting
greedily on Q^E is one step of policy improvement over the expert (Bertsekas's rollout, learned):
it is at least as good as the expert where Q^E is right, and ``deviate_margin`` (the planners)
keeps the expert's action unless another one's Q^E is clearly above it.

Q(s', .; theta') is the same for a transition until theta' is next copied, so it is kept in the
replay memory's cache (``ReplayMemory.target_q``) and only the transitions not computed under the
current theta' go through the target network. The numbers are the ones the whole minibatch would
give: on one thread a row of a matrix product does not depend on the other rows, except that
fewer than ``MIN_ROWS`` rows take another kernel (measured), so fewer stale rows are computed
together with other rows of the minibatch, up to ``MIN_ROWS``. With more threads rows do depend
on the row count, so the cache is used on one thread only (the default).

All of it is public torch: autograd (``loss.backward()``) and ``torch.optim.Adam(fused=True)``, stepped
through its documented functional form (``flat_params.adam_step``: the same kernel, without the wrapper);
the parameters and gradients live in flat buffers (``planners.dqn.flat_params``), so zeroing and
clipping the gradients are one operation each and Adam steps a few tensors, not one per layer.
The learner's defaults are ``DQNConfig`` (planners/dqn/config.py, re-exported here).
"""

from __future__ import annotations

import itertools

import numpy as np
import torch
from torch.nn import functional as F

from planners.dqn.config import DQNConfig
from planners.dqn.flat_params import FlatParameters, adam_step
from planners.dqn.network import make_network
from planners.dqn.replay import Minibatch, ReplayMemory

__all__ = ["DQNAgent", "DQNConfig", "epsilon"]

TINY = 1e-30  # Adam moments below this are set to 0 (see DQNAgent.flush_tiny_moments)
FLUSH_EVERY = 64  # updates
MIN_ROWS = 4  # fewer rows in a product take another BLAS kernel, with other roundings (measured)
_TARGET_KEYS = itertools.count()  # one key per target network state, unique in the process


def epsilon(cfg: DQNConfig, episodes: int) -> float:
    """epsilon after ``episodes`` finished episodes: geometric decay, 0 once below eps_expt."""
    e = cfg.eps_start * cfg.eps_decay**episodes
    return e if e >= cfg.eps_expt else 0.0


def _padded(rows: np.ndarray, n: int) -> np.ndarray:
    """``rows`` and other rows of an n-row minibatch, MIN_ROWS in all (all n rows, in order, when
    n <= MIN_ROWS: then the product is the one the whole minibatch makes)."""
    if n <= MIN_ROWS:
        return np.arange(n)
    have = set(rows.tolist())
    others = [i for i in range(MIN_ROWS + len(have)) if i not in have][: MIN_ROWS - len(have)]  # the lowest rows not in ``rows``
    return np.concatenate([rows, np.array(others, dtype=rows.dtype)])


class DQNAgent:
    def __init__(self, cfg: DQNConfig, obs_dim: int, n_actions: int, seed: int = 0, kind: str = "moves"):
        """``kind`` picks the network (``network.make_network``): the MLP, or the map CNN for ``map-moves``."""
        torch.set_num_threads(cfg.threads)
        torch.manual_seed(seed)
        self.cfg = cfg
        self.obs_dim, self.n_actions = obs_dim, n_actions
        self.policy = make_network(kind, obs_dim, n_actions, cfg.hidden, cfg.dueling)
        self.target = make_network(kind, obs_dim, n_actions, cfg.hidden, cfg.dueling)
        self.target.load_state_dict(self.policy.state_dict())
        self.target.requires_grad_(False)
        self.target_key = next(_TARGET_KEYS)
        self.params = list(self.policy.parameters())
        self.flat = FlatParameters(self.params)
        self.grads = self.flat.grads
        # stepped by flat_params.adam_step, which skips step()'s wrapper: register no step hook on it
        self.optimizer = torch.optim.Adam(self.flat.stepped, lr=cfg.lr, fused=True)
        self.updates = 0
        self.batch = Minibatch(obs_dim, n_actions, cfg.batch)

    def greedy(self, obs: np.ndarray, mask: np.ndarray, expert: np.ndarray | None = None) -> np.ndarray:
        """The greedy actions; with ``expert`` given, as the planners act (``deviate_margin``)."""
        return self.policy.greedy_actions(obs, mask, expert, self.cfg.deviate_margin)

    def act(self, obs: np.ndarray, mask: np.ndarray, eps: float, rng: np.random.Generator,
            base: np.ndarray | None = None, expert: np.ndarray | None = None) -> np.ndarray:
        """epsilon-greedy over the open actions of each row (a batch of envs, one forward pass);
        ``base``: the actions to take when not exploring (e.g. the expert's; -1 where there is none:
        the greedy one), instead of the greedy ones; ``expert``: the expert's actions, for the
        greedy ones to keep by ``deviate_margin`` as the planners do."""
        explore = rng.uniform(size=len(obs)) < eps
        given = base is not None and bool((base >= 0).all())
        # The forward pass is skipped when every env explores or every action is given.
        actions = np.zeros(len(obs), dtype=np.int64) if explore.all() or given else self.greedy(obs, mask, expert)
        if base is not None:
            actions = np.where(base >= 0, base, actions)
        if explore.any():  # a uniformly drawn open action: the k-th open one, k uniform below their count
            open_count = mask.sum(axis=1)
            k = np.minimum((rng.uniform(size=len(obs)) * open_count).astype(np.int64), open_count - 1)
            drawn = (mask & (np.cumsum(mask, axis=1) == k[:, None] + 1)).argmax(axis=1)
            actions = np.where(explore, drawn, actions)
        return actions

    def update_from(self, memory: ReplayMemory, idx: np.ndarray) -> float:
        """One gradient update on the memory's transitions ``idx``; returns the loss."""
        b = memory.gather(idx, self.batch)
        # With more threads a product's rows depend on how many there are (measured: 5-7 and 9-11
        # rows differ from the same rows of 64), so the cache would make numbers depend on what
        # it holds, and a resumed run (cache cleared) differ from an uninterrupted one.
        cached = self.cached_target_q(memory, idx, b) if self.cfg.threads == 1 else None
        return self.learn(b, cached)

    def update(self, obs, action, ret, discount, next_obs, next_mask, expert=-1, next_expert=-1) -> float:
        """One gradient update on a minibatch given as NumPy arrays; returns the loss."""
        return self.learn(self.batch.fill(obs, action, ret, discount, next_obs, next_mask, expert, next_expert))

    def cached_target_q(self, memory: ReplayMemory, idx: np.ndarray, b: Minibatch) -> np.ndarray:
        """Q(s', .; theta') of the transitions ``idx`` (gathered in ``b``), computing only the rows
        the memory's cache does not hold for the current theta'."""
        key = self.target_key
        stale = np.flatnonzero(memory.target_key[idx] != key)
        if len(stale):
            slots, first = np.unique(idx[stale], return_index=True)
            rows = stale[first]  # minibatch rows of the distinct stale transitions
            if len(rows) < MIN_ROWS:
                rows = _padded(rows, len(idx))
                slots = idx[rows]
            with torch.inference_mode():
                q = self.target(torch.from_numpy(b.views["next_obs"][rows])).numpy()  # NumPy indexing: half the cost of a tensor index
            memory.target_q[slots] = q
            memory.target_key[slots] = key
        return memory.target_q[idx]

    def td_target(self, b: Minibatch, q_next_target: np.ndarray | None = None) -> torch.Tensor:
        """T = R + discount * Q(s', a*; theta'), a* the best open action by theta (double) or theta',
        or the expert's where known (``bootstrap="expert"``) (``q_next_target``: Q(s', .; theta')
        already known)."""
        v = b.views
        given = None  # the expert's open action in s' per row, -1 where it has none
        if self.cfg.bootstrap == "expert":
            e = v["next_expert"]
            given = np.where((e >= 0) & v["next_mask"][b.rows, e.clip(min=0)], e, -1)
        with torch.inference_mode():
            if q_next_target is None:
                q_next_target = self.target(b.s_next).numpy()
            argmax_rows = given is None or bool((given < 0).any())  # else no argmax is needed
            if argmax_rows:
                chooser = self.policy(b.s_next).numpy() if self.cfg.double else q_next_target
        # The rest is a handful of elementwise operations on G x actions numbers, done in NumPy on
        # the same memory: cheaper than as torch operations, each of which costs its dispatch.
        # (A next state always has an open action; at a terminal the discount is 0 anyway.)
        best = np.where(v["next_mask"], chooser, -np.inf).argmax(axis=1) if argmax_rows else given
        if given is not None:
            best = np.where(given >= 0, given, best)
        return torch.from_numpy(v["ret"] + v["discount"] * q_next_target[b.rows, best])[:, None]  # (G, 1)

    def learn(self, b: Minibatch, q_next_target: np.ndarray | None = None) -> float:
        """One gradient step on the minibatch: Huber(Q(s, a; theta), T), clipped, Adam; theta' copied
        every ``target_every`` updates."""
        target = self.td_target(b, q_next_target)
        q = self.policy(b.s)
        chosen = q.gather(1, b.action[:, None])  # Q(s, a; theta), (G, 1)
        loss = F.huber_loss(chosen, target, delta=self.cfg.huber_delta)
        if self.cfg.expert_margin > 0:
            loss = loss + self.cfg.expert_margin * self.margin_loss(q, b)
        self.grads.zero_()  # optimizer.zero_grad(set_to_none=False), on the flat buffer
        loss.backward()
        self.clip_gradient()
        adam_step(self.optimizer)
        self.updates += 1
        if self.updates % FLUSH_EVERY == 0:
            self.flush_tiny_moments()
        if self.updates % self.cfg.target_every == 0:
            self.sync_target()
        return loss.item()

    def margin_loss(self, q: torch.Tensor, b: Minibatch) -> torch.Tensor:
        """DQfD's supervised term: mean over the labelled rows of max_a [Q(s, a) + l(a_E, a)] - Q(s, a_E)."""
        labelled = b.expert >= 0
        a_e = b.expert.clamp(min=0)[:, None]
        margins = torch.full_like(q, self.cfg.margin).scatter_(1, a_e, 0.0)
        per_row = (q + margins).amax(dim=1, keepdim=True) - q.gather(1, a_e)
        return per_row[labelled].sum() / labelled.sum().clamp(min=1)

    def flush_tiny_moments(self) -> None:
        """Set Adam's moments below ``TINY`` to 0, so that none decays into a float32 denormal.

        A parameter whose gradient stays exactly 0 (an input feature that is 0 in every sampled
        state, a dead ReLU) has its first moment multiplied by beta1 every update, down through
        the denormals below 1.2e-38, where every operation on it costs a microcode assist on x86:
        that made the Adam step several times slower in training (measured). A moment below 1e-30
        moves its weight by at most lr * 1e-30 / eps per step, far below a float32 ulp of any
        weight, and one needs more than 170 updates at beta1 = 0.9 to get from 1e-30 to 1.2e-38,
        so zeroing them every FLUSH_EVERY updates changes no weight and keeps every denormal out.
        (Plain tensor operations on the optimizer's state; no floating-point mode is changed.)
        """
        with torch.no_grad():
            for state in self.optimizer.state.values():
                for key in ("exp_avg", "exp_avg_sq"):
                    m = state[key]
                    m.masked_fill_(m.abs() < TINY, 0.0)

    def clip_gradient(self) -> None:
        """``nn.utils.clip_grad_norm_(params, grad_clip)`` on the flat buffer: scale the gradient by
        grad_clip / (norm + 1e-6) when that is below 1."""
        coef = self.cfg.grad_clip / (float(torch.linalg.vector_norm(self.grads)) + 1e-6)
        if coef < 1.0:
            self.grads.mul_(coef)

    def optimizer_state(self) -> dict:
        """Adam's state as ``Adam(policy.parameters())`` would hold it: one entry per layer."""
        return self.flat.layer_state(self.optimizer)

    def load_optimizer_state(self, state: dict) -> None:
        self.flat.load_layer_state(self.optimizer, state)

    def sync_target(self) -> None:
        self.target.load_state_dict(self.policy.state_dict())
        self.target_changed()

    def target_changed(self) -> None:
        """theta' was set: a new key, so the memory's cached Q(s', .; theta') no longer applies."""
        self.target_key = next(_TARGET_KEYS)
