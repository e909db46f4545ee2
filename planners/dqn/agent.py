"""The DQN learner: policy network theta, target network theta' (copied every U updates), Adam,
Huber loss, gradient-norm clipping, double-DQN targets (default) and masked action selection.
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

    @torch.inference_mode()
    def greedy(self, obs: np.ndarray, mask: np.ndarray) -> np.ndarray:
        q = self.policy(torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32)))
        return masked_argmax(q, torch.from_numpy(mask.astype(bool))).numpy()

    def act(self, obs: np.ndarray, mask: np.ndarray, eps: float, rng: np.random.Generator) -> np.ndarray:
        """epsilon-greedy over the open actions of each row (a batch of envs, one forward pass)."""
        explore = rng.uniform(size=len(obs)) < eps
        # The forward pass is skipped when every env explores (it draws no random numbers).
        actions = np.zeros(len(obs), dtype=np.int64) if explore.all() else self.greedy(obs, mask)
        for i in np.flatnonzero(explore):
            open_ = np.flatnonzero(mask[i])
            actions[i] = open_[rng.integers(len(open_))]
        return actions

    def update(self, obs, action, ret, discount, next_obs, next_mask) -> float:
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
        self.updates += 1
        if self.updates % self.cfg.target_every == 0:
            self.sync_target()
        return loss.item()

    def sync_target(self) -> None:
        self.target.load_state_dict(self.policy.state_dict())
