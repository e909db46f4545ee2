"""Replay memory of size H (the paper's Algorithm 1) with combined experience replay.

Until the memory is full transitions are appended; once full, a new transition overwrites a slot
chosen uniformly at random (the paper's "random placement"), not the oldest one. Every sampled
minibatch of G contains the newest transition (combined experience replay, Zhang and Sutton 2017)
plus G - 1 drawn uniformly from the memory.

A transition stores the state, the action, the (n-step or macro) return, the discount to apply
to the bootstrap (gamma ** steps, 0 at a terminal), the next state and its action mask.
"""

from __future__ import annotations

import numpy as np

FIELDS = ("obs", "action", "ret", "discount", "next_obs", "next_mask")


class ReplayMemory:
    def __init__(self, capacity: int, obs_dim: int, n_actions: int, rng: np.random.Generator):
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
        self.size = 0
        self.newest = -1
        self.added = 0

    def __len__(self) -> int:
        return self.size

    def add(self, obs, action, ret, discount, next_obs, next_mask) -> int:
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
        self.newest = i
        self.added += 1
        return i

    def sample_indices(self, batch: int) -> np.ndarray:
        if self.size == 0:
            raise ValueError("replay memory is empty")
        idx = self.rng.integers(self.size, size=batch)
        idx[0] = self.newest
        return idx

    def state(self) -> dict[str, np.ndarray]:
        n = self.size
        arrays = {f: getattr(self, f)[:n] for f in FIELDS}
        arrays["meta"] = np.array([self.size, self.newest, self.added], dtype=np.int64)
        return arrays

    def load_state(self, arrays: dict[str, np.ndarray]) -> None:
        size, newest, added = (int(v) for v in arrays["meta"])
        if size > self.capacity:
            raise ValueError(f"replay memory holds {size} transitions, capacity is {self.capacity}")
        for f in FIELDS:
            a = arrays[f]
            if a.shape[1:] != getattr(self, f).shape[1:] or len(a) != size:
                raise ValueError(f"replay memory field {f}: shape {a.shape} does not fit this network")
            getattr(self, f)[:size] = a
        self.size, self.newest, self.added = size, newest, added
