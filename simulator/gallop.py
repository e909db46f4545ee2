"""A galloping search run for many sorted segments of one array together (NumPy, O(log n) steps)."""

from __future__ import annotations

import numpy as np


def gallop(times: np.ndarray, before: np.ndarray, end: np.ndarray, t: float) -> np.ndarray:
    """Per segment [before[i], end[i]) of ``times`` (each sorted), the index after its last value
    at or before t, searched from ``before``: the relay bank's per-relay next arrival index."""
    lo, hi = before.copy(), end.copy()
    # Gallop from each segment's first value (probes 1, 2, 4, ... ahead: few steps when a sync
    # brings a few packets per relay), then bisect the last stride.
    stride = np.ones(len(lo), dtype=np.int64)
    open_ = lo < end
    while open_.any():
        probe = np.minimum(lo + stride - 1, end - 1)
        le = times[np.where(open_, probe, 0)] <= t
        ahead = open_ & le
        hi = np.where(open_ & ~le, probe, hi)
        lo = np.where(ahead, probe + 1, lo)
        stride = np.where(ahead, stride * 2, stride)
        open_ = ahead & (lo < end)
    while True:
        open_ = lo < hi
        if not open_.any():
            return lo
        mid = (lo + hi) >> 1
        le = times[np.where(open_, mid, 0)] <= t
        lo = np.where(open_ & le, mid + 1, lo)
        hi = np.where(open_ & ~le, mid, hi)
