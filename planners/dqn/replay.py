"""Replay memory of size H (the paper's Algorithm 1) with combined experience replay.

Until the memory is full transitions are appended; once full, a new transition overwrites a slot
chosen uniformly at random (the paper's "random placement"), not the oldest one. Every sampled
minibatch of G contains the newest transition (combined experience replay, Zhang and Sutton 2017)
plus G - 1 drawn uniformly from the memory.

A transition stores the state, the action, the (n-step or macro) return, the discount to apply
to the bootstrap (gamma ** steps, 0 at a terminal), the next state and its action mask, and the
expert's action in the state and in the next state (-1: none; the margin loss and the expert
bootstrap of ``planners.dqn.agent`` read them).

Beside each transition the memory keeps a cache for the learner: Q(s', .; theta') and the key of
the target network that computed it (``target_key``, -1: none). The target network changes only
every U updates, so a transition sampled again before then needs no new forward pass; writing a
transition, or loading a memory, clears its entry.
"""

from __future__ import annotations

import numpy as np
import torch

FIELDS = ("obs", "action", "ret", "discount", "next_obs", "next_mask", "expert", "next_expert")


REPLAY_BUDGET_BYTES = 8 * 2**30  # the arrays of a replay memory, allocated up front


class ReplayTooLarge(ValueError):
    """A replay memory whose arrays would exceed ``REPLAY_BUDGET_BYTES``."""


def replay_bytes(capacity: int, obs_dim: int, n_actions: int) -> int:
    """Bytes of ``ReplayMemory``'s arrays per transition: two float32 observations, the next mask
    (bool) and the cached target Q (float32) per action, the action, the two expert labels and the
    target key (int64), the return and the discount (float32)."""
    return int(capacity) * (8 * int(obs_dim) + 5 * int(n_actions) + 40)  # Python ints: no int64 overflow


class ReplayMemory:
    def __init__(self, capacity: int, obs_dim: int, n_actions: int, rng: np.random.Generator):
        need = replay_bytes(capacity, obs_dim, n_actions)
        if need > REPLAY_BUDGET_BYTES:
            raise ReplayTooLarge(f"{capacity} transitions of {obs_dim} features need {need / 2**30:.1f} GiB of "
                                 f"replay arrays; at most {REPLAY_BUDGET_BYTES / 2**30:.0f} GiB")
        if capacity < 1:
            raise ValueError(f"replay capacity: must be at least 1, got {capacity}")
        self.capacity = capacity
        self.rng = rng
        self.obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.action = np.zeros(capacity, dtype=np.int64)
        self.ret = np.zeros(capacity, dtype=np.float32)
        self.discount = np.zeros(capacity, dtype=np.float32)
        self.next_mask = np.zeros((capacity, n_actions), dtype=bool)
        self.expert = np.full(capacity, -1, dtype=np.int64)
        self.next_expert = np.full(capacity, -1, dtype=np.int64)
        self.target_q = np.zeros((capacity, n_actions), dtype=np.float32)
        self.target_key = np.full(capacity, -1, dtype=np.int64)
        self.size = 0
        self.newest = -1
        self.added = 0

    def __len__(self) -> int:
        return self.size

    def add(self, obs, action, ret, discount, next_obs, next_mask, expert: int = -1, next_expert: int = -1) -> int:
        if self.size < self.capacity:
            i = self.size
            self.size += 1
        else:
            i = int(self.rng.integers(self.capacity))
        self.obs[i] = obs
        self.action[i] = action
        self.ret[i] = ret
        self.discount[i] = discount
        self.next_obs[i] = next_obs
        self.next_mask[i] = next_mask
        self.expert[i] = expert
        self.next_expert[i] = next_expert
        self.target_key[i] = -1
        self.newest = i
        self.added += 1
        return i

    def sample_indices(self, batch: int) -> np.ndarray:
        if self.size == 0:
            raise ValueError("replay memory is empty")
        idx = self.rng.integers(self.size, size=batch)
        idx[0] = self.newest
        return idx

    def gather(self, idx: np.ndarray, out: Minibatch) -> Minibatch:
        """Copy the transitions ``idx`` into ``out``'s preallocated tensors (resized if needed)."""
        out.resize(len(idx))
        v = out.views
        for f in FIELDS:
            np.take(getattr(self, f), idx, axis=0, out=v[f])
        return out

    def state(self) -> dict[str, np.ndarray]:
        n = self.size
        arrays = {f: getattr(self, f)[:n] for f in FIELDS}
        arrays["meta"] = np.array([self.size, self.newest, self.added], dtype=np.int64)
        return arrays

    def load_state(self, arrays: dict[str, np.ndarray]) -> None:
        size, newest, added = (int(v) for v in arrays["meta"])
        if size > self.capacity:
            raise ValueError(f"replay memory holds {size} transitions, capacity is {self.capacity}")
        arrays = dict(arrays)
        for f in ("expert", "next_expert"):  # a checkpoint from before labels
            arrays.setdefault(f, np.full(size, -1, dtype=np.int64))
        for f in FIELDS:
            a = arrays[f]
            if a.shape[1:] != getattr(self, f).shape[1:] or len(a) != size:
                raise ValueError(f"replay memory field {f}: shape {a.shape} does not fit this network")
            getattr(self, f)[:size] = a
        self.target_key[:] = -1
        self.size, self.newest, self.added = size, newest, added


class Minibatch:
    """A minibatch of G transitions as torch tensors, allocated once and refilled in place.

    ``views`` are NumPy arrays sharing the tensors' memory (``Tensor.numpy()``), so filling them
    (``ReplayMemory.gather``, ``fill``) fills the tensors without a copy. ``s`` and ``s_next`` are
    the two halves of ``x`` = [s; s'], so one forward pass can take both.
    """

    def __init__(self, obs_dim: int, n_actions: int, g: int = 0):
        self.obs_dim, self.n_actions, self.g = obs_dim, n_actions, -1
        self.resize(g)

    def resize(self, g: int) -> None:
        if g == self.g:
            return
        self.g = g
        self.x = torch.zeros(2 * g, self.obs_dim)
        self.s, self.s_next = self.x[:g], self.x[g:]
        self.action = torch.zeros(g, dtype=torch.int64)
        self.ret = torch.zeros(g)
        self.discount = torch.zeros(g)
        self.next_mask = torch.zeros(g, self.n_actions, dtype=torch.bool)
        self.expert = torch.full((g,), -1, dtype=torch.int64)
        self.next_expert = torch.full((g,), -1, dtype=torch.int64)
        self.rows = np.arange(g)
        self.views = {"obs": self.s.numpy(), "action": self.action.numpy(), "ret": self.ret.numpy(),
                      "discount": self.discount.numpy(), "next_obs": self.s_next.numpy(),
                      "next_mask": self.next_mask.numpy(), "expert": self.expert.numpy(),
                      "next_expert": self.next_expert.numpy()}

    def fill(self, obs, action, ret, discount, next_obs, next_mask, expert=-1, next_expert=-1) -> Minibatch:
        """Copy a minibatch given as arrays (one per field, same order as ``FIELDS``)."""
        self.resize(len(obs))
        for f, a in zip(FIELDS, (obs, action, ret, discount, next_obs, next_mask, expert, next_expert)):
            self.views[f][...] = a
        return self
