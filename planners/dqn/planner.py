"""The learned planners: ``dqn`` (the paper's four moves) and ``dqn-target`` (picks the next target,
a path follower flies there). Both load a model shipped in ``planners/dqn/models`` unless given
``model=PATH``; a bad model raises ``CheckpointError`` naming the file and the problem.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from planners.base import Planner, SeededPlanner
from planners.navigation import decision
from planners.dqn.checkpoint import CheckpointError, load_state_dict, network_shape, read_model
from planners.dqn.config import check_deviate_margin, check_macro_switch
from planners.dqn.encodings import move_encoding, target_encoding
from planners.dqn.macro_planner import MacroPlanner
from planners.dqn.network import QNetwork
from planners.end_game import EndGame
from simulator.moves import MOVE_ORDER
from simulator.observation import Decision, Observation

MODELS = Path(__file__).parent / "models"
# The four-move planner's exploring share when deciding, by the encoding its model reads: greedy,
# but a moves-v1 model cycles next to its pad when greedy and was served with 0.2 (see DQNPlanner).
DEFAULT_EPSILON = {"moves-v1": 0.2}
# One read-only Decision per move: the four-move planner has no target to report.
_MOVE_DECISIONS = [decision(mv) for mv in MOVE_ORDER]


def load_network(path: str | Path, kind: str) -> tuple[QNetwork, dict]:
    meta, tensors, stem = read_model(path)
    if meta["kind"] != kind:
        raise CheckpointError(f"{stem}.json: a {meta['kind']!r} model, this planner needs a {kind!r} model")
    hidden, dueling = network_shape(meta, stem.with_suffix(".json"), (256, 256))
    net = QNetwork(meta["obs_dim"], meta["n_actions"], hidden, dueling)
    load_state_dict(net, tensors, stem.with_suffix(".safetensors"))
    net.eval()
    return net, meta


class _Learned(Planner):
    learned = True
    kind: str
    models_dir = MODELS

    def __init__(self, model: str | Path | None = None, threads: int = 1):
        torch.set_num_threads(threads)
        self.model_path = self.model_stem(model)
        self.net, self.meta = load_network(self.model_path, self.kind)
        self.model_version = f"{self.meta['encoding_version']}@{self.model_path.stem}"
        try:  # the acting rule the model records (DQNConfig.deviate_margin)
            margin = check_deviate_margin((self.meta.get("config") or {}).get("deviate_margin"))
        except ValueError as e:
            raise CheckpointError(f"{self.model_path}.json: config.{e}") from None
        self.deviate_margin = None if margin is None else float(margin)

    @property
    def costly(self) -> bool:
        """A model whose encoding carries lookahead's choice runs lookahead for every observation
        (the target planners add their macro switch: ``MacroPlanner.costly``)."""
        return self.encoding.expert is not None

    def _check_deviate_margin(self) -> None:
        if self.deviate_margin is not None and self.encoding.expert is None:
            raise CheckpointError(f"{self.model_path}.json: config.deviate_margin needs an encoding that carries "
                                  f"lookahead's action, not {self.encoding.version}")

    def _best(self, features: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """The best open action per row: the network's own masked argmax (``QNetwork.greedy_actions``,
        the forward pass training uses), so in-process and served decisions are the trained ones;
        with the model's ``deviate_margin``, lookahead's action (read from the features) unless
        another is more than that margin better."""
        expert = None if self.deviate_margin is None else self.encoding.expert(features)
        return self.net.greedy_actions(features, mask, expert, self.deviate_margin)


class DQNPlanner(SeededPlanner, _Learned):
    """The four-move DQN, acting epsilon-greedily (``epsilon``; 0 is purely greedy).

    The shipped model reads ``moves-plans-v1`` (lookahead's move and target beside the
    ``moves-v1`` features, ``planners.dqn.encoding_move_plans``) and acts greedily. A ``moves-v1``
    model (the encoding alone, e.g. ``models/moves-v1.*``, shipped before) falls into short cycles
    next to its pad when acting greedily, so it explores with epsilon = 0.2 by default, as it was
    served (docs/dqn.md). With epsilon > 0 the draw is a hash of the episode seed, the time and the
    position, as in ``random``: the same observation always gets the same move, in-process or over
    HTTP, and an exploring move is a uniformly drawn open (safe) one.
    """

    name = "dqn"
    description = ("the paper's DQN over north/east/south/west(/hover), safety-masked; the shipped model reads "
                   "lookahead's advice and acts greedily")
    kind = "moves"
    default_model = "default"

    def __init__(self, model: str | Path | None = None, threads: int = 1, epsilon: float | None = None,
                 seed: int = 0):
        """``epsilon`` None: the default of the model's encoding (``DEFAULT_EPSILON``, else 0)."""
        if epsilon is not None and not 0.0 <= epsilon <= 1.0:
            raise ValueError(f"epsilon: must be between 0 and 1, got {epsilon}")
        super().__init__(model, threads)
        self.encoding = move_encoding(self.meta["encoding_version"])
        self._check_deviate_margin()
        if epsilon is None:
            epsilon = DEFAULT_EPSILON.get(self.encoding.version, 0.0)
        self.epsilon, self.seed = float(epsilon), seed

    def decide(self, obs: Observation) -> Decision:
        return self.decide_batch([obs])[0]

    def decide_batch(self, observations: Sequence[Observation]) -> list[Decision]:
        if not observations:
            return []
        if len(observations) == 1:
            features, mask = self.encoding.encode(observations[0])
            features, mask = features[None], mask[None]
        else:  # one vectorised encoding of the whole batch, one forward pass
            features, mask = self.encoding.encode_batch(observations)
        best = self._best(features, mask)
        if self.epsilon > 0:
            for i, obs in enumerate(observations):
                explore, pick = _draws(self.seed, obs)
                if explore < self.epsilon:
                    open_ = np.flatnonzero(mask[i])
                    best[i] = open_[int(pick * len(open_))]
        return [_MOVE_DECISIONS[int(a)] for a in best]


def _draws(seed: int, obs: Observation) -> tuple[float, float]:
    """Two uniforms in [0, 1) fixed by (seed, time, position)."""
    x, y = obs.position
    h = hashlib.blake2b(b"%d,%d,%d,%d" % (seed, round(obs.time_s * 1000), x, y), digest_size=16).digest()
    return int.from_bytes(h[:8], "little") / 2**64, int.from_bytes(h[8:], "little") / 2**64


class DQNTargetPlanner(MacroPlanner, _Learned):
    """The Q-network's pick flown as a macro (``MacroPlanner``), with the switch its model was trained
    with, and in the last slots of the horizon the end game by rollouts (``planners.end_game``;
    ``end_game=False``: the network's macros alone, as ``dqn-target-no-end-game`` serves them)."""

    name = "dqn-target"
    description = ("DQN choosing the next target (a relay, or parking at a safe spot); a path follower flies the "
                   "moves; the last 100 slots planned by rollouts")
    kind = "targets"
    default_model = "target"
    end_game_default = True
    end_game: EndGame | None = None  # (ppo-target, which shares the rest, plays without one)

    def __init__(self, model: str | Path | None = None, threads: int = 1, end_game: bool | None = None):
        super().__init__(model, threads)
        self.encoding = target_encoding(self.meta["encoding_version"])
        self._check_deviate_margin()
        self._start_macros()
        self.end_game = EndGame() if (self.end_game_default if end_game is None else end_game) else None

    def decide(self, obs: Observation) -> Decision:
        return self._end_game_move(obs, super().decide(obs))

    def decide_batch(self, observations: Sequence[Observation]) -> list[Decision]:
        return [self._end_game_move(o, d) for o, d in zip(observations, super().decide_batch(observations))]

    def _end_game_move(self, obs: Observation, d: Decision) -> Decision:
        """``d``, or the end game's better move (the macro goes on from where that move leads)."""
        return d if self.end_game is None else self.end_game.decide(obs, d)

    def _start_macros(self) -> None:
        """No macro yet, and the macro switch the model records (``RunSpec.macro_switch``; a model trained
        before 2026-12-24 was trained with it on relay trips only, and is served with it on parking too)."""
        self.macro = None
        run = self.meta.get("run") or {}
        if not isinstance(run, dict):
            raise CheckpointError(f"{self.model_path}.json: run must be an object")
        try:
            self.macro_switch = check_macro_switch(run.get("macro_switch"))
        except ValueError as e:
            raise CheckpointError(f"{self.model_path}.json: run.{e}") from None


class DQNTargetNoEndGamePlanner(DQNTargetPlanner):
    """``dqn-target`` without the end game: the network's macros to the horizon."""

    name = "dqn-target-no-end-game"
    description = "dqn-target without the end game by rollouts: the network's macros to the horizon"
    end_game_default = False
