"""The ages of collected packets, in collection order, computed in bulk where it is cheap.

Most collections complete a run of a chunk's oldest packets: such a collection only notes
(time, first index, count), and the ages of all the runs noted are computed in one NumPy pass
when they are read or before the chunk's times go (one pass instead of a NumPy call per
collection, on a path taken every few slots). Ages given as arrays (packets carried over from an
earlier chunk, or runs with dropped packets between them) keep their place in the order.
"""

from __future__ import annotations

import numpy as np


class LatencyLog:
    def __init__(self) -> None:
        self._arrays: list[np.ndarray] = []
        self._runs: list[tuple[float, int, int]] = []  # (t, first, count) into the current times

    def add_run(self, t: float, first: int, count: int) -> None:
        """Packets ``first .. first + count - 1`` of the current chunk, collected at ``t``."""
        self._runs.append((t, first, count))

    def add(self, ages: np.ndarray, times: np.ndarray) -> None:
        """Ages already computed; ``times``: the current chunk's arrival times (for the runs before)."""
        self.settle(times)
        self._arrays.append(ages)

    def settle(self, times: np.ndarray) -> None:
        """Compute the runs noted so far from ``times``, the chunk they index."""
        if not self._runs:
            return
        t, first, count = (np.array(c) for c in zip(*self._runs))
        starts = np.cumsum(count) - count
        index = np.repeat(first - starts, count) + np.arange(int(count.sum()))
        self._arrays.append(np.repeat(t, count) - times[index])
        self._runs.clear()

    def arrays(self, times: np.ndarray) -> list[np.ndarray]:
        """Every age so far, as arrays in collection order (several collections to an array)."""
        self.settle(times)
        return self._arrays
