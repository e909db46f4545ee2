"""Grid geometry shared by the model and the planners."""

from __future__ import annotations

import math

EPS = 1e-9


def disk_offsets(radius_cells: float) -> list[tuple[int, int]]:
    """Cell offsets (dx, dy) within Euclidean ``radius_cells`` of a cell (the collection range)."""
    r = int(math.floor(radius_cells + EPS))
    return [
        (dx, dy)
        for dx in range(-r, r + 1)
        for dy in range(-r, r + 1)
        if dx * dx + dy * dy <= radius_cells * radius_cells + EPS
    ]
