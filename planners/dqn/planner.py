"""The learned planners: ``dqn`` (the paper's four moves) and ``dqn-target`` (picks the next target,
a path follower flies there). Both load a model shipped in ``planners/dqn/models`` unless given
``model=PATH``; a bad model raises ``CheckpointError`` naming the file and the problem.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from planners.base import Planner
from planners.dqn.checkpoint import CheckpointError, load_state_dict, read_model
from planners.dqn.encoding import encode_moves, encode_targets
from planners.dqn.macro import Macro
from planners.dqn.network import QNetwork, masked_argmax
from planners.dqn.target_env import macro_for
from simulator.moves import MOVE_ORDER
from simulator.observation import Decision, Observation

MODELS = Path(__file__).parent / "models"


def load_network(path: str | Path, kind: str) -> tuple[QNetwork, dict]:
    meta, tensors, stem = read_model(path)
    if meta["kind"] != kind:
        raise CheckpointError(f"{stem}.json: a {meta['kind']!r} model, this planner needs a {kind!r} model")
    cfg = meta.get("config", {})
    try:
        hidden = tuple(int(h) for h in cfg.get("hidden", (256, 256)))
    except (TypeError, ValueError):
        raise CheckpointError(f"{stem}.json: config.hidden must be a list of layer widths") from None
    net = QNetwork(meta["obs_dim"], meta["n_actions"], hidden, bool(cfg.get("dueling", False)))
    load_state_dict(net, tensors, stem.with_suffix(".safetensors"))
    net.eval()
    return net, meta


class _Learned(Planner):
    learned = True
    kind: str
    default_model: str

    def __init__(self, model: str | Path | None = None, threads: int = 1):
        torch.set_num_threads(threads)
        self.model_path = Path(model) if model is not None else MODELS / self.default_model
        self.net, self.meta = load_network(self.model_path, self.kind)
        self.model_version = f"{self.meta['encoding_version']}@{self.model_path.stem}"

    @torch.no_grad()
    def _best(self, features: np.ndarray, mask: np.ndarray) -> np.ndarray:
        q = self.net(torch.from_numpy(np.ascontiguousarray(features, dtype=np.float32)))
        return masked_argmax(q, torch.from_numpy(mask)).numpy()


class DQNPlanner(_Learned):
    name = "dqn"
    description = "the paper's DQN over north/east/south/west(/hover), safety-masked"
    kind = "moves"
    default_model = "default"

    def decide(self, obs: Observation) -> Decision:
        return self.decide_batch([obs])[0]

    def decide_batch(self, observations: Sequence[Observation]) -> list[Decision]:
        if not observations:
            return []
        encoded = [encode_moves(o) for o in observations]
        best = self._best(np.stack([f for f, _ in encoded]), np.stack([m for _, m in encoded]))
        return [Decision(move=MOVE_ORDER[int(a)]) for a in best]


class DQNTargetPlanner(_Learned):
    """Keeps the current macro between calls (reset() clears it), exactly as the env plays it."""

    name = "dqn-target"
    description = "DQN choosing the next target (a relay, or parking at a safe spot); a path follower flies"
    kind = "targets"
    default_model = "target"

    def __init__(self, model: str | Path | None = None, threads: int = 1):
        super().__init__(model, threads)
        self.macro: Macro | None = None

    def reset(self, seed: int | None = None) -> None:
        self.macro = None

    def _choose(self, obs: Observation) -> Macro:
        features, mask, cand = encode_targets(obs)
        action = int(self._best(features[None], mask[None])[0])
        return macro_for(action, cand, obs)

    def decide(self, obs: Observation) -> Decision:
        mv = self.macro.next_move(obs) if self.macro is not None else None
        if mv is None:
            self.macro = self._choose(obs)
            mv = self.macro.next_move(obs)
            if mv is None:
                self.macro = Macro("park")
                mv = self.macro.next_move(obs)
        m = self.macro
        if m.kind == "relay" and not m.homing and m.relay_id in obs.relays.id:
            i = obs.relays.id.index(m.relay_id)
            return Decision(move=mv, target=[obs.relays.x[i], obs.relays.y[i]], target_kind="relay")
        return Decision(move=mv, target_kind="safe_spot")
