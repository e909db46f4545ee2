"""The Q-network: an MLP over the encoded observation, optionally with a dueling head.

``forward`` is the one Q forward pass: training backpropagates through it, and acting (the
trainer's epsilon-greedy, its greedy evaluation, the ``dqn`` planners and hence the service) goes
through ``greedy_actions``, which calls it. The layers are called as the ``addmm`` that
``nn.Linear`` itself runs for 2-D input (so the numbers are the same) rather than through
``nn.Sequential``: for one observation the module-call overhead costs more than the arithmetic.
"""

from __future__ import annotations

import torch
from torch import nn

from planners.dqn.q_layers import add_q_layers, greedy_actions


class QNetwork(nn.Module):
    def __init__(self, in_dim: int, n_actions: int, hidden: tuple[int, ...], dueling: bool = False):
        super().__init__()
        add_q_layers(self, in_dim, n_actions, hidden, dueling)
        self._hidden = [m for m in self.body if isinstance(m, nn.Linear)]  # a plain list: not re-registered

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Q(x, .) for a batch of encoded observations, shape (rows, n_actions)."""
        for layer in self._hidden:
            x = _linear(x, layer).relu_()
        if self.dueling:
            a = _linear(x, self.advantage)
            return _linear(x, self.value) + a - a.mean(dim=1, keepdim=True)
        return _linear(x, self.head)

    greedy_actions = greedy_actions  # the masked argmax (q_layers), shared with the map network


def _linear(x: torch.Tensor, layer: nn.Linear) -> torch.Tensor:
    """``nn.Linear`` on a batch of rows: the ``addmm`` its ``F.linear`` runs for 2-D input, called
    directly (one dispatch fewer per layer)."""
    return torch.addmm(layer.bias, x, layer.weight.t())


def make_network(kind: str, in_dim: int, n_actions: int, hidden: tuple[int, ...], dueling: bool = False) -> nn.Module:
    """The Q-network of a model kind: the map CNN (``planners.dqn.map_network``) for ``map-moves``,
    else the MLP above."""
    if kind == "map-moves":
        from planners.dqn.map_network import MapQNetwork

        return MapQNetwork(n_actions, hidden, dueling)
    return QNetwork(in_dim, n_actions, hidden, dueling)


def masked_argmax(q: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    return q.masked_fill(~mask, float("-inf")).argmax(dim=1)
