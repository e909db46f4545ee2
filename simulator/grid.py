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


def cells_in_range(relay_cells: list[list[int]], grid: int, radius_cells: float) -> dict[tuple[int, int], frozenset[int]]:
    """cell -> the relays (by index) in collection range of it, for cells on the grid."""
    table: dict[tuple[int, int], set[int]] = {}
    offsets = disk_offsets(radius_cells)
    for k, (rx, ry) in enumerate(relay_cells):
        for dx, dy in offsets:
            cx, cy = rx + dx, ry + dy
            if 0 <= cx < grid and 0 <= cy < grid:
                table.setdefault((cx, cy), set()).add(k)
    return {c: frozenset(v) for c, v in table.items()}
