"""The encodings a target-picking model may be trained on, by the version its model file records.

``targets`` (``planners.dqn.encoding``) describes the candidates as they are; ``plans``
(``planners.dqn.encoding_plans``) adds lookahead's score of the best plan through each, and
``plans-v2`` also opens lookahead's pick. Both have
the same actions (park, or one of ``CANDIDATES`` relays) and the same macros, so the env, the
planners and the exported actors only need to know which one a model reads.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from planners.dqn.encoding import TARGETS_DIM, TARGETS_VERSION, encode_targets, encode_targets_batch
from planners.dqn.encoding_plans import (
    PLANS_DIM,
    PLANS_V2,
    PLANS_VERSION,
    encode_plans,
    encode_plans_batch,
    encode_plans_v2,
    encode_plans_v2_batch,
)


@dataclass(frozen=True)
class TargetEncoding:
    version: str
    dim: int
    encode: Callable  # Observation -> (features, mask, candidates)
    encode_batch: Callable  # [Observation] -> (features (n, dim), masks, [candidates])


TARGET_ENCODINGS = {
    TARGETS_VERSION: TargetEncoding(TARGETS_VERSION, TARGETS_DIM, encode_targets, encode_targets_batch),
    PLANS_VERSION: TargetEncoding(PLANS_VERSION, PLANS_DIM, encode_plans, encode_plans_batch),
    PLANS_V2: TargetEncoding(PLANS_V2, PLANS_DIM, encode_plans_v2, encode_plans_v2_batch),
}


def target_encoding(version: str) -> TargetEncoding:
    """The encoding of that version; ValueError naming the known ones otherwise."""
    try:
        return TARGET_ENCODINGS[version]
    except KeyError:
        raise ValueError(f"encoding {version!r}: this code knows {sorted(TARGET_ENCODINGS)}") from None
