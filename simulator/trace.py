"""The episode trace: one row per slot (and per recharge), with each row's per-relay buffered bits."""

from __future__ import annotations

import numpy as np

# target_x, target_y: the cell the planner said it heads for (its Decision's target), -1 when none
TRACE_FIELDS = ("time_s", "x", "y", "action", "refused", "energy_j", "bits", "relay", "reward", "target_x", "target_y")


class Trace:
    """One row per slot (and per recharge); columns are read as attributes (``trace.x``), and
    ``buffered`` holds each row's per-relay buffered bits."""

    def __init__(self) -> None:
        self.rows: list[tuple] = []
        self.buffered: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self.rows)

    def __getattr__(self, name: str) -> list:
        if name in TRACE_FIELDS:
            i = TRACE_FIELDS.index(name)
            return [row[i] for row in self.rows]
        raise AttributeError(name)
