"""``ppo-target``: the target-picking planner of ``dqn-target`` with a MaskablePPO actor in place
of the Q-network.

Everything but the network is ``DQNTargetPlanner``'s: the observation goes through
``planners.dqn.encoding.encode_targets`` (or its batch form), the chosen action becomes a
``planners.dqn.macro.Macro`` via ``macro_for``, and the macro is flown by the same path follower
and kept between calls the same way (``reset`` clears it). Only ``_best`` differs: the argmax of
the actor's logits over the open actions (greedy). It plays without ``dqn-target``'s end game
(``planners.end_game``): its numbers are the learner's own. Loading reads ``planners/ppo/models/target``
unless ``model=PATH`` is given; nothing here imports stable_baselines3 or gymnasium.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from planners.dqn.planner import DQNTargetPlanner
from planners.dqn.encodings import target_encoding
from planners.ppo.network import read_actor

MODELS = Path(__file__).parent / "models"


class PPOTargetPlanner(DQNTargetPlanner):
    name = "ppo-target"
    description = "masked PPO choosing the next target (a relay, or parking at a safe spot); a path follower flies the moves"
    models_dir = MODELS
    default_model = "target"

    def __init__(self, model: str | Path | None = None, threads: int = 1):
        # not DQNTargetPlanner.__init__: that loads a Q-network; the rest of its state is the macro
        torch.set_num_threads(threads)
        self.model_path = self.model_stem(model)
        self.net, self.meta, _ = read_actor(self.model_path)
        self.model_version = f"{self.meta['encoding_version']}@ppo-{self.model_path.stem}"
        self.encoding = target_encoding(self.meta["encoding_version"])
        self._start_macros()

    def _best(self, features: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """The open action with the largest logit per row (the policy's deterministic choice)."""
        return self.net.greedy_actions(features, mask)
