"""The ``moves-plans`` encoding of the four-move DQN: ``moves-v1`` plus where lookahead is heading.

``moves-v1`` (``planners.dqn.encoding.encode_moves``) tells a four-move network how each move
changes its distance to the 8 nearest relays and to a safe spot. What it cannot tell is where a
trip *should* go: lookahead's choice depends on its whole plan (which relay, in what order, how
long to wait on the pad first), and a four-move DQN trained on ``moves-v1`` with lookahead's moves
as DQfD labels did not learn to imitate them (docs/dqn.md, "Learning from lookahead"). As
``plans-v2`` does for the target-picking DQN, this encoding hands lookahead's judgement to the
network, and the network learns where to depart from it. After the ``moves-v1`` features:

- per move (``MOVE_ORDER``): 1 if it is lookahead's move in this state;
- per move: how it changes the Manhattan distance to lookahead's target (-1, 0, +1; 0 for hover
  and when lookahead has no target);
- lookahead heads for a relay; it heads for (or stays on) a safe spot; the Manhattan distance to
  its target over the grid size.

Lookahead's move is always open in the mask (it passes greedy's energy guard, which is what the
``moves-v1`` mask approximates), so the margin loss can always pull towards it
(``lookahead_moves`` reads it back from the features). Lookahead is stateless and deterministic:
this is a pure function of the observation, so in-process, env and service give the same numbers.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from planners.dqn.encoding import MOVES_DIM, N_MOVES, encode_moves, encode_moves_batch
from planners.lookahead import LOOKAHEAD
from simulator.moves import MOVE_ORDER
from simulator.observation import Observation

__all__ = ["MOVE_PLANS_DIM", "MOVE_PLANS_VERSION", "encode_move_plans", "encode_move_plans_batch", "lookahead_moves"]

MOVE_PLANS_VERSION = "moves-plans-v1"
_EXTRA = 2 * N_MOVES + 3
MOVE_PLANS_DIM = MOVES_DIM + _EXTRA
_FLAGS = slice(MOVES_DIM, MOVES_DIM + N_MOVES)

_DELTAS = [mv.delta for mv in MOVE_ORDER]


def _lookahead_part(obs: Observation) -> tuple[np.ndarray, int]:
    """The extra features and lookahead's move (an index into MOVE_ORDER)."""
    choice = LOOKAHEAD.decide(obs)
    move = MOVE_ORDER.index(choice.move)
    extra = np.zeros(_EXTRA, dtype=np.float32)
    extra[move] = 1.0
    if choice.target is not None:
        x, y = obs.position
        tx, ty = choice.target
        now = abs(tx - x) + abs(ty - y)
        for i, (dx, dy) in enumerate(_DELTAS):
            nx, ny = min(max(x + dx, 0), obs.grid_size - 1), min(max(y + dy, 0), obs.grid_size - 1)
            extra[N_MOVES + i] = abs(tx - nx) + abs(ty - ny) - now
        extra[-3] = choice.target_kind == "relay"
        extra[-2] = choice.target_kind == "safe_spot"
        extra[-1] = now / obs.grid_size
    return extra, move


def encode_move_plans(obs: Observation) -> tuple[np.ndarray, np.ndarray]:
    """Features (MOVE_PLANS_DIM,) and the move mask (N_MOVES,), lookahead's move open."""
    features, mask = encode_moves(obs)
    extra, move = _lookahead_part(obs)
    mask[move] = True
    return np.concatenate([features, extra]), mask


def encode_move_plans_batch(observations: Sequence[Observation]) -> tuple[np.ndarray, np.ndarray]:
    """``encode_move_plans`` of every observation (lookahead decides one observation at a time)."""
    features, mask = encode_moves_batch(observations)
    extra = np.zeros((len(observations), _EXTRA), dtype=np.float32)
    for i, obs in enumerate(observations):
        extra[i], move = _lookahead_part(obs)
        mask[i, move] = True
    return np.concatenate([features, extra], axis=1), mask


def lookahead_moves(features: np.ndarray) -> np.ndarray:
    """Lookahead's move (index into MOVE_ORDER) of each row of ``moves-plans`` features."""
    return features[:, _FLAGS].argmax(axis=1).astype(np.int64)
