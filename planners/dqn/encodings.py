"""The encodings a model may be trained on, by the version its model file records.

Target-picking models (``dqn-target``, ``ppo-target``): ``targets`` (``planners.dqn.encoding``)
describes the candidates as they are; ``plans`` (``planners.dqn.encoding_plans``) adds lookahead's
score of the best plan through each, and ``plans-v2`` also opens lookahead's pick. All have the
same actions (park, or one of ``CANDIDATES`` relays) and the same macros, so the env, the planners
and the exported actors only need to know which one a model reads.

Four-move models (``dqn``): ``moves-v1`` (``planners.dqn.encoding``), and ``moves-plans-v1``
(``planners.dqn.encoding_move_plans``), which adds lookahead's move and target. Same actions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from planners.dqn.encoding import (
    MOVES_DIM,
    MOVES_VERSION,
    TARGETS_DIM,
    TARGETS_VERSION,
    encode_moves,
    encode_moves_batch,
    encode_targets,
    encode_targets_batch,
)
from planners.dqn.encoding_move_plans import (
    MOVE_PLANS_DIM,
    MOVE_PLANS_VERSION,
    encode_move_plans,
    encode_move_plans_batch,
    lookahead_moves,
)
from planners.dqn.encoding_plans import (
    PLANS_DIM,
    PLANS_V2,
    PLANS_VERSION,
    encode_plans,
    encode_plans_batch,
    encode_plans_v2,
    encode_plans_v2_batch,
    lookahead_actions,
)


@dataclass(frozen=True)
class Encoding:
    """For a target model ``encode`` gives (features, mask, candidates) and ``encode_batch``
    (features (n, dim), masks, [candidates]); for a four-move model (features, mask) and
    (features (n, dim), masks)."""

    version: str
    dim: int
    encode: Callable
    encode_batch: Callable
    expert: Callable | None = None  # features (n, dim) -> lookahead's action per row, where they carry it


TARGET_ENCODINGS = {
    TARGETS_VERSION: Encoding(TARGETS_VERSION, TARGETS_DIM, encode_targets, encode_targets_batch),
    PLANS_VERSION: Encoding(PLANS_VERSION, PLANS_DIM, encode_plans, encode_plans_batch, lookahead_actions),
    PLANS_V2: Encoding(PLANS_V2, PLANS_DIM, encode_plans_v2, encode_plans_v2_batch, lookahead_actions),
}


MOVE_ENCODINGS = {
    MOVES_VERSION: Encoding(MOVES_VERSION, MOVES_DIM, encode_moves, encode_moves_batch),
    MOVE_PLANS_VERSION: Encoding(MOVE_PLANS_VERSION, MOVE_PLANS_DIM, encode_move_plans, encode_move_plans_batch,
                                 lookahead_moves),
}


def encodings_of(kind: str) -> dict[str, Encoding]:
    """The encodings a model of that kind may read ({} for a kind with its own, the map model)."""
    return {"targets": TARGET_ENCODINGS, "moves": MOVE_ENCODINGS}.get(kind, {})


def target_encoding(version: str) -> Encoding:
    """The target encoding of that version; ValueError naming the known ones otherwise."""
    return _known(TARGET_ENCODINGS, version)


def move_encoding(version: str) -> Encoding:
    """The four-move encoding of that version; ValueError naming the known ones otherwise."""
    return _known(MOVE_ENCODINGS, version)


def _known(table: dict, version: str) -> Encoding:
    try:
        return table[version]
    except KeyError:
        raise ValueError(f"encoding {version!r}: this code knows {sorted(table)}") from None
