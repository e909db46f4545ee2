"""The Q-network of ``dqn-map``: a small CNN per map view, then an MLP with the scalar inputs.

Input rows are ``map_encoding.encode_map`` rows (local map, global map, scalars, flattened). Each
map view goes through two 3x3 convolutions (the second with stride 2) with ReLUs, as Bayerlein et
al.'s DDQN runs a small CNN over its local and global maps; the two flattened feature maps and the
scalars are concatenated into an MLP of ``hidden`` layers and a (dueling, optionally) head. Plain
public torch modules; ``greedy_actions`` is the masked argmax every user of the network acts by.
"""

from __future__ import annotations

import torch
from torch import nn

from planners.dqn.map_encoding import GLOBAL, GLOBAL_SIZE, LOCAL, LOCAL_SIZE, N_CHANNELS, N_SCALARS
from planners.dqn.q_layers import add_q_layers, greedy_actions

CONV = (8, 16)  # channels of the two convolutions of each view


def _tower() -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(N_CHANNELS, CONV[0], 3, padding=1), nn.ReLU(),
        nn.Conv2d(CONV[0], CONV[1], 3, stride=2, padding=1), nn.ReLU(),
        nn.Flatten(),
    )


def _side_after(side: int) -> int:
    return (side + 1) // 2  # the stride-2 convolution with padding 1


class MapQNetwork(nn.Module):
    def __init__(self, n_actions: int, hidden: tuple[int, ...], dueling: bool = False):
        super().__init__()
        self.local = _tower()
        self.pooled = _tower()
        features = CONV[1] * (_side_after(LOCAL) ** 2 + _side_after(GLOBAL) ** 2) + N_SCALARS
        add_q_layers(self, features, n_actions, hidden, dueling)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Q(x, .) for a batch of encoded rows, shape (rows, n_actions)."""
        n = x.shape[0]
        local = x[:, :LOCAL_SIZE].reshape(n, N_CHANNELS, LOCAL, LOCAL)
        pooled = x[:, LOCAL_SIZE : LOCAL_SIZE + GLOBAL_SIZE].reshape(n, N_CHANNELS, GLOBAL, GLOBAL)
        scalars = x[:, LOCAL_SIZE + GLOBAL_SIZE :]
        z = self.body(torch.cat([self.local(local), self.pooled(pooled), scalars], dim=1))
        if self.dueling:
            a = self.advantage(z)
            return self.value(z) + a - a.mean(dim=1, keepdim=True)
        return self.head(z)

    greedy_actions = greedy_actions  # the masked argmax over this network's Q, as QNetwork's
