"""The MLP body and Q head(s) shared by the DQN's networks (``network.QNetwork``, ``map_network.MapQNetwork``)."""

from __future__ import annotations

from torch import nn


def add_q_layers(module: nn.Module, in_dim: int, n_actions: int, hidden: tuple[int, ...], dueling: bool) -> None:
    """Give ``module`` the MLP ``body`` (Linear + ReLU per width) and the Q head: ``head``, or
    ``value`` + ``advantage`` when dueling. The module names are the model files' tensor names."""
    layers: list[nn.Module] = []
    last = in_dim
    for h in hidden:
        layers += [nn.Linear(last, h), nn.ReLU()]
        last = h
    module.body = nn.Sequential(*layers)
    module.dueling = dueling
    if dueling:
        module.value = nn.Linear(last, 1)
        module.advantage = nn.Linear(last, n_actions)
    else:
        module.head = nn.Linear(last, n_actions)
