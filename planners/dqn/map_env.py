"""The four-move env with the map-centred observation of ``dqn-map`` (``planners.dqn.map_encoding``).

The same moves, mask, rewards and worlds as ``CollectorSimEnv``; the observation is ``encode_map``
with a ``VisitHistory`` started afresh at every reset, exactly as the ``dqn-map`` planner keeps it.
"""

from __future__ import annotations

import numpy as np

from planners.dqn.encoding import MOVES_VERSION
from planners.dqn.encodings import Encoding
from planners.dqn.env import CollectorSimEnv
from planners.dqn.map_encoding import MAP_DIM, MAP_VERSION, VisitHistory, encode_map
from simulator.observation import Observation


class MapMovesEnv(CollectorSimEnv):
    encoding_version = MAP_VERSION

    def _encoding_for(self, version: str) -> Encoding:
        if version != MOVES_VERSION:
            raise ValueError(f"encoding: the map env reads {MAP_VERSION} only, got {version!r}")
        return super()._encoding_for(version)  # the base env's; this env encodes with encode_map

    def obs_dim(self) -> int:
        return MAP_DIM

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self.history = VisitHistory()
        return super().reset(seed=seed, options=options)

    def encode(self, obs: Observation) -> tuple[np.ndarray, np.ndarray]:
        return encode_map(obs, self.history)
