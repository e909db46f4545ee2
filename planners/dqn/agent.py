"""The DQN learner: policy network theta, target network theta' (copied every U updates), Adam,
Huber loss, gradient-norm clipping, double-DQN targets (default) and masked action selection.

For the plain MLP (not dueling) the update is written out by hand, with no autograd graph: one
forward of theta over [s; s'] (over s alone with plain DQN targets) and one of theta' over s' into
preallocated float32 buffers, the backward as matmuls into one flat gradient buffer, clipping on
that buffer and the fused Adam kernel called directly on the optimizer's own state (bit-identical
to ``optimizer.step()`` under the same floating-point mode, so the checkpoint format is unchanged;
the kernel runs with float32 denormals flushed to zero, see ``_manual_update``).
tests/test_dqn_core.py checks it against the autograd update.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
import torch
from torch import nn

from planners.dqn.network import QNetwork, masked_argmax


@dataclass
class DQNConfig:
    hidden: tuple[int, ...] = (256, 256)
    dueling: bool = False
    double: bool = True
    gamma: float = 0.99
    lr: float = 5e-4
    batch: int = 128  # G
    memory: int = 100_000  # H
    target_every: int = 1000  # U, in gradient updates
    train_every: int = 1  # env steps (summed over envs) per gradient update
    learning_starts: int = 1000
    n_step: int = 1
    grad_clip: float = 10.0
    huber_delta: float = 1.0
    eps_start: float = 1.0
    eps_decay: float = 0.97  # per episode
    eps_expt: float = 0.02  # below this the policy stops exploring (epsilon becomes 0)
    envs: int = 4
    threads: int = 1
    extra: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        return d

    @classmethod
    def from_json(cls, d: dict) -> DQNConfig:
        known = set(cls.__dataclass_fields__)
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"config: unknown field(s) {sorted(unknown)}")
        d = dict(d)
        if "hidden" in d:
            d["hidden"] = tuple(int(h) for h in d["hidden"])
        return cls(**d)


def epsilon(cfg: DQNConfig, episodes: int) -> float:
    """epsilon after ``episodes`` finished episodes: geometric decay, 0 once below eps_expt."""
    e = cfg.eps_start * cfg.eps_decay**episodes
    return e if e >= cfg.eps_expt else 0.0


class DQNAgent:
    def __init__(self, cfg: DQNConfig, obs_dim: int, n_actions: int, seed: int = 0):
        torch.set_num_threads(cfg.threads)
        torch.manual_seed(seed)
        self.cfg = cfg
        self.obs_dim, self.n_actions = obs_dim, n_actions
        self.policy = QNetwork(obs_dim, n_actions, cfg.hidden, cfg.dueling)
        self.target = QNetwork(obs_dim, n_actions, cfg.hidden, cfg.dueling)
        self.target.load_state_dict(self.policy.state_dict())
        self.target.requires_grad_(False)
        self.optimizer = torch.optim.Adam(self.policy.parameters(), lr=cfg.lr, fused=True)
        self.updates = 0
        self.loss_fn = nn.HuberLoss(delta=cfg.huber_delta)
        # Plain MLPs take the hand-written update below (no autograd); dueling heads use autograd.
        self._manual = not cfg.dueling
        if self._manual:
            self._setup_manual()

    # --- the hand-written update (plain MLP) ---------------------------------------------------

    def _setup_manual(self) -> None:
        """Preallocated batch buffers and one flat gradient buffer the parameters' .grad views into.

        The update then needs no autograd graph: one forward of theta over [s; s'] (the s' half
        only chooses the double-DQN action, the s half is backpropagated; plain DQN: s only), one
        forward of theta' over s', and the backward written out with matmuls into the gradient buffer.
        """
        self._grad_flat = torch.zeros(sum(p.numel() for p in self.policy.parameters()))
        self._point_grads()
        self._policy_layers = _linear_layers(self.policy)
        self._target_layers = _linear_layers(self.target)
        self._buffers(self.cfg.batch)

    def _point_grads(self) -> None:
        """Make every parameter's .grad a view into the flat buffer (keeping its current values)."""
        off = 0
        for p in self.policy.parameters():
            view = self._grad_flat[off:off + p.numel()].view_as(p)
            if p.grad is not view:
                view.copy_(p.grad if p.grad is not None else torch.zeros_like(p))
                p.grad = view
            off += p.numel()

    def _buffers(self, g: int) -> None:
        """(Re)allocate the batch buffers for minibatches of ``g`` (all float32 but indices and masks)."""
        if getattr(self, "_g", None) == g:
            return
        self._g = g
        widths = [w.shape[0] for w, _, _ in self._policy_layers]  # hidden..., n_actions
        self._x = torch.zeros(2 * g, self.obs_dim)  # [s; s']
        self._action = torch.zeros(g, 1, dtype=torch.int64)
        self._ret = torch.zeros(g)
        self._discount = torch.zeros(g)
        self._closed = torch.zeros(g, self.n_actions, dtype=torch.bool)  # ~next_mask
        rows = 2 * g if self.cfg.double else g
        # The Q outputs are computed transposed, (n_actions, rows) = W h^T: with only 5 columns MKL's
        # product is 2.5x faster that way round (8.6 vs 22 us for 256 rows, measured).
        hp = [torch.zeros(rows, n) for n in widths[:-1]] + [torch.zeros(widths[-1], rows).t()]
        ht = [torch.zeros(g, n) for n in widths[:-1]] + [torch.zeros(widths[-1], g).t()]
        dh = [torch.zeros(g, n) for n in widths]  # gradients w.r.t. each layer's output (s half)
        s, s_next = self._x[:g], self._x[g:]
        last = len(widths) - 1
        # The layer calls with every view made once: (bias, input, weight or weight^T, output, kind):
        # hidden layers out = relu(b + h W^T), the output layer out^T = W h^T + b.
        self._forward = [
            [(b, inputs[i], wt, outs[i], "hidden") if i < last else (b[:, None], inputs[i].t(), w, outs[i].t(), "head")
             for i, (w, wt, b) in enumerate(layers)]
            for layers, outs, inputs in (
                (self._target_layers, ht, [s_next] + ht[:-1]),
                (self._policy_layers, hp, [self._x if self.cfg.double else s] + hp[:-1]),
            )
        ]
        # Backward, output layer first: (d, d^T, layer input, weight, weight grad, bias grad,
        # d below and the activation below, both None at the first layer).
        acts = [s] + [h[:g] for h in hp[:-1]]
        self._backward = [
            (dh[i], dh[i].t(), acts[i], w, w.grad, b.grad, dh[i - 1] if i else None, acts[i] if i else None)
            for i, (w, _, b) in reversed(list(enumerate(self._policy_layers)))
        ]
        self._np = {"s": s.numpy(), "s_next": s_next.numpy(), "q": hp[-1][:g].numpy(),
                    "q_next": hp[-1][g:].numpy() if self.cfg.double else None, "q_next_target": ht[-1].numpy(),
                    "d_out": dh[-1].numpy(), "closed": self._closed.numpy(), "action": self._action.numpy()[:, 0],
                    "ret": self._ret.numpy(), "discount": self._discount.numpy(), "rows": np.arange(g)}

    def _adam_step(self) -> None:
        """``self.optimizer.step()`` without its Python wrapper: the same fused kernel on the same state.

        Only for the plain setting this agent builds (one param group, no amsgrad, weight decay,
        maximize or grad scaling); the first step (state creation) goes through the optimizer. The
        kernel's tensor lists are rebuilt only when the optimizer's state object is replaced
        (``load_state_dict`` on resume); the per-parameter step counters then become views of one
        tensor, so counting a step is one addition.
        """
        opt = self.optimizer
        cached = getattr(self, "_adam_lists", None)
        if cached is None or cached[0] is not opt.state:
            group = opt.param_groups[0]
            params = group["params"]
            states = [opt.state.get(p) for p in params]
            if any(not st for st in states):
                opt.step()
                return
            counter = torch.stack([st["step"] for st in states])
            for i, st in enumerate(states):
                st["step"] = counter[i]
            cached = self._adam_lists = (opt.state, group, params, [p.grad for p in params],
                                         [st["exp_avg"] for st in states], [st["exp_avg_sq"] for st in states],
                                         [st["step"] for st in states], counter)
        _, group, params, grads, exp_avg, exp_avg_sq, steps, counter = cached
        counter.add_(1)
        beta1, beta2 = group["betas"]
        torch._fused_adam_(params, grads, exp_avg, exp_avg_sq, [], steps, amsgrad=False, lr=group["lr"],
                           beta1=beta1, beta2=beta2, weight_decay=group["weight_decay"], eps=group["eps"],
                           maximize=False, grad_scale=None, found_inf=None)

    def update_from(self, memory, idx: np.ndarray) -> float:
        """One update on the memory's transitions ``idx``, gathered straight into the batch buffers."""
        if not self._manual:
            return self.update(memory.obs[idx], memory.action[idx], memory.ret[idx], memory.discount[idx],
                               memory.next_obs[idx], memory.next_mask[idx])
        g = len(idx)
        self._buffers(g)
        v = self._np
        np.take(memory.obs, idx, axis=0, out=v["s"])
        np.take(memory.next_obs, idx, axis=0, out=v["s_next"])
        np.take(memory.action, idx, out=v["action"])
        np.take(memory.ret, idx, out=v["ret"])
        np.take(memory.discount, idx, out=v["discount"])
        closed = v["closed"]
        np.take(memory.next_mask, idx, axis=0, out=closed)
        np.logical_not(closed, out=closed)
        return self._manual_update()

    def _manual_update(self) -> float:
        with torch.no_grad():
            # theta' over s' (no gradient); theta over [s; s'] (plain DQN: s): the s half is
            # backpropagated, the s' half picks the double-DQN action
            for layers in self._forward:
                for b, h, w, out, kind in layers:
                    if kind == "hidden":
                        torch.addmm(b, h, w, out=out).relu_()
                    else:
                        torch.mm(w, h, out=out).add_(b)
            loss = self._td_gradient()
            # backward through the layers, s half only; the output gradient is d_out (set above)
            for d, d_t, h, w, w_grad, b_grad, d_below, h_below in self._backward:
                torch.mm(d_t, h, out=w_grad)
                torch.sum(d, 0, out=b_grad)
                if d_below is not None:
                    torch.mm(d, w, out=d_below)
                    torch.ops.aten.threshold_backward.grad_input(d_below, h_below, 0.0, grad_input=d_below)  # ReLU'
            # gradient-norm clipping as clip_grad_norm_ (coefficient max_norm / (norm + 1e-6), at most 1),
            # the coefficient computed in double precision on the CPU
            coef = self.cfg.grad_clip / (float(torch.linalg.vector_norm(self._grad_flat)) + 1e-6)
            if coef < 1.0:
                self._grad_flat.mul_(coef)
            # Adam's first moments decay by beta1 each update, so many of them sink into float32
            # denormals, which made the Adam kernel ~1.8x slower (220 vs 125 us, measured). Flushing
            # them to zero inside this one kernel changes values below 1.2e-38 only; the flag is
            # per thread and is set back to torch's default (off) right after.
            torch.set_flush_denormal(True)
            try:
                self._adam_step()
            finally:
                torch.set_flush_denormal(False)
        self.updates += 1
        if self.updates % self.cfg.target_every == 0:
            self.sync_target()
        return loss

    def _td_gradient(self) -> float:
        """The TD target, the Huber loss and its gradient w.r.t. the Q outputs (into ``d_out``).

        On 128 x 5 arrays these are a dozen tiny operations; in NumPy each costs a few us, in torch
        10-25 us right after the large matrix products (measured), so they run on NumPy views of
        the same buffers. Every step is an elementwise IEEE float32 operation, as in autograd.
        """
        cfg, v = self.cfg, self._np
        q_next_target, rows, action = v["q_next_target"], v["rows"], v["action"]
        # Double DQN: theta picks the next action, theta' values it; both only among open moves.
        chooser = v["q_next"] if cfg.double else q_next_target
        best = np.where(v["closed"], np.float32(-np.inf), chooser).argmax(axis=1)
        # (A next state always has an open move; at a terminal the discount is 0 anyway.)
        target = v["ret"] + v["discount"] * q_next_target[rows, best]
        diff = v["q"][rows, action] - target
        # Huber: with m = min(|diff|, delta), loss = m (|diff| - m / 2) and d loss / d diff = sign(diff) m
        a = np.abs(diff)
        m = np.minimum(a, np.float32(cfg.huber_delta))
        loss = float((m * (a - np.float32(0.5) * m)).mean())
        d_out = v["d_out"]
        d_out.fill(0.0)
        # d(mean Huber)/d(chosen) = clamp(chosen - target, -delta, delta) / G, on the taken action only
        d_out[rows, action] = np.copysign(m, diff) / np.float32(len(rows))
        return loss

    @torch.no_grad()
    def greedy(self, obs: np.ndarray, mask: np.ndarray) -> np.ndarray:
        x = torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32))
        if self._manual:  # the same layers without the nn.Module call overhead
            q = x
            for _, wt, b in self._policy_layers[:-1]:
                q = torch.addmm(b, q, wt).relu_()
            _, wt, b = self._policy_layers[-1]
            q = torch.addmm(b, q, wt)
        else:
            q = self.policy(x)
        return np.where(mask, q.numpy(), -np.inf).argmax(axis=1)

    def act(self, obs: np.ndarray, mask: np.ndarray, eps: float, rng: np.random.Generator) -> np.ndarray:
        """epsilon-greedy over the open actions of each row (a batch of envs, one forward pass)."""
        explore = rng.uniform(size=len(obs)) < eps
        # The forward pass is skipped when every env explores.
        actions = np.zeros(len(obs), dtype=np.int64) if explore.all() else self.greedy(obs, mask)
        if explore.any():  # a uniformly drawn open action: the k-th open one, k uniform below their count
            open_count = mask.sum(axis=1)
            k = np.minimum((rng.uniform(size=len(obs)) * open_count).astype(np.int64), open_count - 1)
            drawn = (mask & (np.cumsum(mask, axis=1) == k[:, None] + 1)).argmax(axis=1)
            actions = np.where(explore, drawn, actions)
        return actions

    def update(self, obs, action, ret, discount, next_obs, next_mask) -> float:
        """One gradient update on a minibatch (numpy arrays); returns the Huber loss."""
        if self._manual:
            self._buffers(len(obs))
            v = self._np
            v["s"][:], v["s_next"][:], v["action"][:], v["ret"][:], v["discount"][:] = obs, next_obs, action, ret, discount
            np.logical_not(next_mask, out=v["closed"])
            return self._manual_update()
        return self._autograd_update(obs, action, ret, discount, next_obs, next_mask)

    def _autograd_update(self, obs, action, ret, discount, next_obs, next_mask) -> float:
        obs_t = torch.from_numpy(obs)
        next_t = torch.from_numpy(next_obs)
        mask_t = torch.from_numpy(next_mask)
        with torch.no_grad():
            q_next_target = self.target(next_t)
            # Double DQN: theta picks the next action, theta' values it; both only among open moves.
            chooser = self.policy(next_t) if self.cfg.double else q_next_target
            best = masked_argmax(chooser, mask_t)
            # (A next state always has an open move; at a terminal the discount is 0 anyway.)
            bootstrap = q_next_target.gather(1, best[:, None]).squeeze(1)
            target = torch.from_numpy(ret) + torch.from_numpy(discount) * bootstrap
        q = self.policy(obs_t)
        chosen = q.gather(1, torch.from_numpy(action)[:, None]).squeeze(1)
        loss = self.loss_fn(chosen, target)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(self.policy.parameters(), self.cfg.grad_clip, foreach=True)
        self.optimizer.step()
        if self._manual:  # zero_grad dropped the flat-buffer views the hand-written update writes into
            self._point_grads()
        self.updates += 1
        if self.updates % self.cfg.target_every == 0:
            self.sync_target()
        return loss.item()

    def sync_target(self) -> None:
        self.target.load_state_dict(self.policy.state_dict())


def _linear_layers(net: QNetwork) -> list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
    """(weight, its transposed view, bias) of a plain MLP's Linear layers, input to output."""
    lins = [m for m in net.body if isinstance(m, nn.Linear)] + [net.head]
    return [(m.weight, m.weight.t(), m.bias) for m in lins]
