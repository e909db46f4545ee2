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
from planners.dqn.checkpoint import CheckpointError, load_state_dict, read_model
from planners.dqn.encoding import encode_moves, encode_moves_batch, encode_targets, encode_targets_batch
from planners.dqn.macro import Macro, macro_for
from planners.dqn.network import QNetwork
from simulator.moves import MOVE_ORDER
from simulator.observation import Decision, Observation

MODELS = Path(__file__).parent / "models"
DEFAULT_EPSILON = 0.2  # the four-move planner's exploring share when deciding (see DQNPlanner)
# One read-only Decision per move: the four-move planner has no target to report.
_MOVE_DECISIONS = [decision(mv) for mv in MOVE_ORDER]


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
        self._numpy_layers()  # read the layers now, so the copies the service makes per episode share them

    def _layers(self) -> tuple | None:
        """The network's parameters as ``(bias, weight.T)`` pairs, read once per network. The forward
        pass below runs the kernel ``nn.Linear`` itself dispatches to for a 2-D input (``addmm``), so
        the Q-values are the same numbers as ``QNetwork.forward`` (tested bit for bit) without the
        nn.Module dispatch, which costs more than the arithmetic for one observation."""
        net = self.net
        cached = getattr(self, "_cached_layers", None)
        if cached is not None and cached[0] is net:
            return cached[1]
        layers = None
        if type(net) is QNetwork and len(net.body) % 2 == 0:
            body = list(net.body)
            pairs = list(zip(body[0::2], body[1::2]))
            if all(type(a) is torch.nn.Linear and type(r) is torch.nn.ReLU and a.bias is not None for a, r in pairs):
                heads = [net.value, net.advantage] if net.dueling else [net.head]
                if all(h.bias is not None for h in heads):
                    layers = (
                        [(a.bias, a.weight.t()) for a, _ in pairs],
                        net.dueling,
                        [(h.bias, h.weight.t()) for h in heads],
                    )
        self._cached_layers = (net, layers)
        return layers

    def _q(self, x: torch.Tensor) -> torch.Tensor:
        layers = self._layers()
        if layers is None:  # an unusual network: its own forward
            return self.net(x)
        linear, dueling, heads = layers
        z = x
        for b, wt in linear:
            z = torch.addmm(b, z, wt).relu_()
        if dueling:
            a = torch.addmm(heads[1][0], z, heads[1][1])
            return torch.addmm(heads[0][0], z, heads[0][1]) + a - a.mean(dim=1, keepdim=True)
        return torch.addmm(heads[0][0], z, heads[0][1])

    def _numpy_layers(self) -> list[tuple[np.ndarray, np.ndarray]] | None:
        """The plain MLP's ``(bias, weight.T)`` as float32 NumPy arrays (read once per network)."""
        cached = getattr(self, "_cached_numpy", None)
        if cached is not None and cached[0] is self.net:
            return cached[1]
        layers = self._layers()
        arrays = None
        if layers is not None and not layers[1]:  # not dueling
            arrays = [(b.detach().numpy(), wt.detach().numpy()) for b, wt in layers[0] + layers[2]]
        self._cached_numpy = (self.net, arrays)
        return arrays

    def _best(self, features: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Masked argmax of the Q-values (first best on ties, as ``network.masked_argmax``).

        Deciding runs the plain MLP in NumPy (float32 GEMMs, like torch's): at one observation per
        request torch's per-operation dispatch cost more than the arithmetic (measured in the
        service: 5,160 vs 3,826 req/s). Both the in-process planner and the service take this
        path, so remote and in-process runs decide alike; training keeps torch."""
        arrays = self._numpy_layers()
        if arrays is None:
            with torch.inference_mode():
                q = self._q(torch.from_numpy(np.ascontiguousarray(features, dtype=np.float32))).numpy()
        else:
            z = np.ascontiguousarray(features, dtype=np.float32)
            for b, wt in arrays[:-1]:
                z = z @ wt
                z += b
                np.maximum(z, 0.0, out=z)
            q = z @ arrays[-1][1] + arrays[-1][0]
        q = np.where(mask, q, -np.inf)
        return q.argmax(axis=1)


class DQNPlanner(SeededPlanner, _Learned):
    """The four-move DQN, acting epsilon-greedily (``epsilon``; 0 is purely greedy).

    Acting purely greedily the shipped model falls into short cycles (north, south, north, ...)
    that a little randomness breaks, as DQN is evaluated with epsilon = 0.05 in Mnih et al. (2015);
    0.2 was chosen on validation seeds (docs/dqn.md). The draw is a hash of the episode seed, the
    time and the position, as in ``random``: the same observation always gets the same move,
    in-process or over HTTP, and an exploring move is a uniformly drawn open (safe) one.
    """

    name = "dqn"
    description = "the paper's DQN over north/east/south/west(/hover), safety-masked, epsilon-greedy (0.2)"
    kind = "moves"
    default_model = "default"

    def __init__(self, model: str | Path | None = None, threads: int = 1, epsilon: float = DEFAULT_EPSILON,
                 seed: int = 0):
        if not 0.0 <= epsilon <= 1.0:
            raise ValueError(f"epsilon: must be between 0 and 1, got {epsilon}")
        super().__init__(model, threads)
        self.epsilon, self.seed = float(epsilon), seed

    def decide(self, obs: Observation) -> Decision:
        return self.decide_batch([obs])[0]

    def decide_batch(self, observations: Sequence[Observation]) -> list[Decision]:
        if not observations:
            return []
        if len(observations) == 1:
            features, mask = encode_moves(observations[0])
            features, mask = features[None], mask[None]
        else:  # one vectorised encoding of the whole batch, one forward pass
            features, mask = encode_moves_batch(observations)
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


class DQNTargetPlanner(_Learned):
    """Keeps the current macro between calls (reset() clears it), exactly as the env plays it."""

    name = "dqn-target"
    description = "DQN choosing the next target (a relay, or parking at a safe spot); a path follower flies"
    fresh_batches = True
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
        return self._decision(obs, self.macro, mv)

    def decide_batch(self, observations: Sequence[Observation]) -> list[Decision]:
        """Each observation decided as by a fresh planner (the first decision of an episode: no
        macro carried over, as the service answers a batch), with one vectorised encoding and one
        forward pass; this planner's own macro is left as it was."""
        if not observations:
            return []
        features, mask, cands = encode_targets_batch(observations)
        actions = self._best(features, mask)
        out = []
        for obs, action, cand in zip(observations, actions, cands):
            macro = macro_for(int(action), cand, obs)
            mv = macro.next_move(obs)
            if mv is None:
                macro = Macro("park")
                mv = macro.next_move(obs)
            out.append(self._decision(obs, macro, mv))
        return out

    @staticmethod
    def _decision(obs: Observation, m: Macro, mv) -> Decision:
        if m.kind == "relay" and not m.homing and m.relay_id in obs.relays.id:
            i = obs.relays.id.index(m.relay_id)
            return Decision(move=mv, target=[obs.relays.x[i], obs.relays.y[i]], target_kind="relay")
        return Decision(move=mv, target_kind="safe_spot")
