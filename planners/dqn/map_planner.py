"""``dqn-map``: the paper's four moves (plus hover) chosen by a CNN over a map-centred observation
with a visit history (``planners.dqn.map_encoding``), acting greedily (epsilon = 0), safety-masked.

The planner keeps one ``VisitHistory`` per episode (``reset`` starts a new one), so over HTTP it is
asked through a session, as the service does for episodic planners. ``decide_batch`` answers each
observation as a freshly reset planner would (a history holding only that observation) and leaves
the planner's own history as it was.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from planners.base import Planner
from planners.dqn.checkpoint import CheckpointError, load_state_dict, network_shape, read_model
from planners.dqn.map_encoding import VisitHistory, encode_map
from planners.dqn.map_network import MapQNetwork
from planners.navigation import decision
from simulator.moves import MOVE_ORDER
from simulator.observation import Decision, Observation

MODELS = Path(__file__).parent / "models"
KIND = "map-moves"
_MOVE_DECISIONS = [decision(mv) for mv in MOVE_ORDER]


def load_map_network(path: str | Path) -> tuple[MapQNetwork, dict]:
    meta, tensors, stem = read_model(path)
    if meta["kind"] != KIND:
        raise CheckpointError(f"{stem}.json: a {meta['kind']!r} model, dqn-map needs a {KIND!r} model")
    hidden, dueling = network_shape(meta, stem.with_suffix(".json"), (128,))
    net = MapQNetwork(meta["n_actions"], hidden, dueling)
    load_state_dict(net, tensors, stem.with_suffix(".safetensors"))
    net.eval()
    return net, meta


class DQNMapPlanner(Planner):
    name = "dqn-map"
    description = "four-move DQN over a map-centred observation with a visit history (CNN), greedy, safety-masked"
    learned = True
    fresh_batches = True
    models_dir = MODELS
    default_model = "map"

    def __init__(self, model: str | Path | None = None, threads: int = 1):
        torch.set_num_threads(threads)
        self.model_path = self.model_stem(model)
        self.net, self.meta = load_map_network(self.model_path)
        self.model_version = f"{self.meta['encoding_version']}@{self.model_path.stem}"
        self.history = VisitHistory()

    def reset(self, seed: int | None = None) -> None:
        self.history = VisitHistory()  # a new object: the service's episode copies share nothing

    def _moves(self, features: np.ndarray, mask: np.ndarray) -> list[Decision]:
        return [_MOVE_DECISIONS[int(a)] for a in self.net.greedy_actions(features, mask)]

    def decide(self, obs: Observation) -> Decision:
        features, mask = encode_map(obs, self.history)
        return self._moves(features[None], mask[None])[0]

    def decide_batch(self, observations: Sequence[Observation]) -> list[Decision]:
        if not observations:
            return []
        rows = [encode_map(o, VisitHistory()) for o in observations]
        return self._moves(np.stack([f for f, _ in rows]), np.stack([m for _, m in rows]))
