"""The PPO actor as served: an MLP (``hidden`` layers with one activation) and a linear action
head, in plain torch, plus its model files (``NAME.safetensors`` + ``NAME.json``).

It is the policy half of a MaskablePPO ``MlpPolicy``: ``mlp_extractor.policy_net`` (Linear,
activation, ...) followed by ``action_net``. The observation goes in unchanged (SB3's flatten
extractor of a 1-D Box is the identity) and the logits come out; acting greedily is the argmax of
the logits over the open actions, which is what ``MaskablePPO.predict(..., deterministic=True)``
returns (its masked categorical sets closed logits to -1e8 and takes the argmax of the
probabilities). Nothing here imports stable_baselines3 or gymnasium: ``planners.ppo.export``
(training side) writes these files from an SB3 zip.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from planners.dqn.checkpoint import (
    CheckpointError, check_count, load_state_dict, model_files, read_json, read_tensors, save_tensors,
)
from planners.dqn.encoding import N_TARGET_ACTIONS, TARGETS_VERSION
from planners.dqn.encodings import TARGET_ENCODINGS
from simulator import atomic

FORMAT = "collector-sim-ppo/1"
ACTIVATIONS = {"tanh": torch.tanh, "relu": F.relu}


class ActorMLP(nn.Module):
    def __init__(self, in_dim: int, n_actions: int, hidden: tuple[int, ...], activation: str = "tanh"):
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation: must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
        self.activation = activation
        self._act = ACTIVATIONS[activation]
        widths = [in_dim, *hidden]
        self.hidden = nn.ModuleList(nn.Linear(a, b) for a, b in zip(widths[:-1], widths[1:]))
        self.head = nn.Linear(widths[-1], n_actions)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The policy logits for a batch of encoded observations, shape (rows, n_actions)."""
        for layer in self.hidden:
            x = self._act(F.linear(x, layer.weight, layer.bias))
        return F.linear(x, self.head.weight, self.head.bias)

    def greedy_actions(self, obs: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """The masked argmax of the logits per row (ties to the first best), NumPy in and out."""
        with torch.inference_mode():
            logits = self(torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32))).numpy()
        return np.where(mask, logits, -np.inf).argmax(axis=1)


def actor_meta(hidden: tuple[int, ...], activation: str, command: list[str], extra: dict | None = None,
               encoding: str = TARGETS_VERSION) -> dict:
    return {
        "format": FORMAT,
        "kind": "targets",
        "algorithm": "MaskablePPO (sb3-contrib), actor only",
        "encoding_version": encoding,
        "obs_dim": TARGET_ENCODINGS[encoding].dim,
        "n_actions": N_TARGET_ACTIONS,
        "hidden": list(hidden),
        "activation": activation,
        "command": command,
        **(extra or {}),
    }


def write_actor(net: ActorMLP, meta: dict, stem: Path) -> tuple[Path, Path]:
    """``stem.safetensors`` then ``stem.json`` (last, so a reader that sees the JSON sees a whole model)."""
    weights, info = Path(stem).with_suffix(".safetensors"), Path(stem).with_suffix(".json")
    save_tensors(net.state_dict(), weights)
    atomic.write_text(info, json.dumps(meta, indent=2, sort_keys=True) + "\n")
    return weights, info


def _meta(info: Path) -> dict:
    meta = read_json(info, FORMAT, "collector-sim PPO model")
    encoding = TARGET_ENCODINGS.get(meta.get("encoding_version"))
    if encoding is None:
        raise CheckpointError(f"{info}: encoding_version {meta.get('encoding_version')!r} is not one this code "
                              f"knows ({', '.join(sorted(TARGET_ENCODINGS))}); retrain the model")
    for key, want in (("obs_dim", encoding.dim), ("n_actions", N_TARGET_ACTIONS)):
        check_count(meta, key, want, info)
    if meta.get("activation") not in ACTIVATIONS:
        raise CheckpointError(f"{info}: activation {meta.get('activation')!r} is not one of {sorted(ACTIVATIONS)}")
    try:
        meta["hidden"] = [int(h) for h in meta["hidden"]]
    except (KeyError, TypeError, ValueError):
        meta["hidden"] = []
    if not meta["hidden"] or min(meta["hidden"]) <= 0:
        raise CheckpointError(f"{info}: hidden must be a list of positive layer widths")
    return meta


def read_actor(path: str | Path) -> tuple[ActorMLP, dict, Path]:
    """The actor of a model given its .safetensors or .json path (or the stem): (net, meta, stem)."""
    info, weights, stem = model_files(path)
    meta = _meta(info)
    net = ActorMLP(meta["obs_dim"], meta["n_actions"], tuple(meta["hidden"]), meta["activation"])
    load_state_dict(net, read_tensors(weights), weights)
    net.eval()
    return net, meta, stem
