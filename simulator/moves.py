"""The Move contract: the paper's four moves, plus hover when a scenario enables it."""

from __future__ import annotations

from enum import Enum
from typing import Annotated

import pydantic


class Move(str, Enum):
    north = "north"
    east = "east"
    south = "south"
    west = "west"
    hover = "hover"

    @property
    def delta(self) -> tuple[int, int]:
        return _DELTAS[self]


# y grows northwards: cell [x, y] with [0, 0] in the south-west corner.
_DELTAS = {
    Move.north: (0, 1),
    Move.east: (1, 0),
    Move.south: (0, -1),
    Move.west: (-1, 0),
    Move.hover: (0, 0),
}

MOVE_ORDER: tuple[Move, ...] = (Move.north, Move.east, Move.south, Move.west, Move.hover)

# Accept the move's name (a string) even in strict models: YAML and JSON carry names.
MoveName = Annotated[Move, pydantic.Strict(False)]
