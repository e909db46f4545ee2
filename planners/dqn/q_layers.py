"""The MLP body and Q head(s) shared by the DQN's networks (``network.QNetwork``, ``map_network.MapQNetwork``),
and their greedy acting rule."""

from __future__ import annotations

import numpy as np
import torch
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


def greedy_actions(net: nn.Module, obs: np.ndarray, mask: np.ndarray, expert: np.ndarray | None = None,
                   margin: float | None = None) -> np.ndarray:
    """The masked argmax of ``net``'s Q over rows of observations (NumPy in and out, no gradient);
    ties go to the first best action, as in ``network.masked_argmax``. With ``expert`` (an action
    per row, -1: none) and ``margin``, a row keeps the expert's open action unless the argmax's Q
    is more than ``margin`` above its Q (``keep_expert``)."""
    with torch.inference_mode():
        q = net(torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32))).numpy()
    return keep_expert(np.where(mask, q, -np.inf), expert, margin)


def keep_expert(q: np.ndarray, expert: np.ndarray | None, margin: float | None) -> np.ndarray:
    """Per row of masked Q values (-inf where closed), the argmax, or the expert's action where it
    is open and the argmax is not more than ``margin`` above it (``margin`` None: the argmax)."""
    best = q.argmax(axis=1)
    if margin is None or expert is None:
        return best
    rows = np.arange(len(q))
    e = np.asarray(expert, dtype=np.int64)
    q_e = q[rows, e.clip(min=0)]
    keep = (e >= 0) & np.isfinite(q_e) & (q[rows, best] - q_e <= margin)
    return np.where(keep, e, best)
