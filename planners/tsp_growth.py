"""Tours of more than ``GROW_FROM`` relays, grown one relay at a time, so a new relay costs little.

A relay set with more than ``GROW_FROM`` relays is put in relay-id order. Its tour is the tour of
its first ``GROW_FROM`` relays (``planners.tsp.solve_tour``), into which each further relay, in id
order, is inserted where it lengthens the tour least, followed by up to ``ROUNDS`` best-improvement
2-opt moves that each cut one of the ``2 * WINDOW`` edges around it. The tour is a pure function of
the relay set (the same set gives the same tour whatever was solved before), and the tour of every
id-order prefix is kept (an LRU bounded in bytes), so when relays appear in id order (the order of
a scenario's clusters) a new set costs one insertion instead of a new search: 0.2 ms instead of
about 2 s at 1,000 relays. Grown tours are 3-4.5 % longer than the local search's on 100 to 1,000
random relays; up to ``GROW_FROM`` relays (every shipped and generated world) nothing changes.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from typing import Callable, Sequence

import numpy as np

GROW_FROM = 64  # sets up to this many relays are solved whole (planners.tsp.solve_tour)
WINDOW = 3  # 2-opt after an insertion cuts one of the 2 * WINDOW edges around the new relay
ROUNDS = 8  # at most this many 2-opt moves per insertion
MEMO_BYTES = 32 << 20  # the prefix tours kept per planner


def _distance(xs: np.ndarray, ys: np.ndarray, u: np.ndarray, v: np.ndarray | int) -> np.ndarray:
    return np.abs(xs[u] - xs[v]) + np.abs(ys[u] - ys[v])


def grow(tour: np.ndarray, xs: np.ndarray, ys: np.ndarray, new: int) -> np.ndarray:
    """``tour`` (point indices) with point ``new`` inserted at its cheapest edge, then 2-opt near it."""
    to_new = _distance(xs, ys, tour, new)
    added = to_new + np.roll(to_new, -1) - _distance(xs, ys, tour, np.roll(tour, -1))
    at = int(np.argmin(added))  # the first of the cheapest edges
    tour = np.concatenate([tour[: at + 1], [new], tour[at + 1 :]])
    n = len(tour)
    columns = np.arange(n)[None, :]
    for _ in range(ROUNDS):
        here = int(np.flatnonzero(tour == new)[0])
        near = (np.arange(here - WINDOW, here + WINDOW) % n)[:, None]  # edges (tour[i], tour[i + 1])
        lo, hi = np.minimum(near, columns), np.maximum(near, columns)
        legal = (hi - lo >= 2) & ~((lo == 0) & (hi == n - 1))  # the two edges must not touch
        a, b, c, d = tour[lo], tour[(lo + 1) % n], tour[hi], tour[(hi + 1) % n]
        gain = _distance(xs, ys, a, c) + _distance(xs, ys, b, d) - _distance(xs, ys, a, b) - _distance(xs, ys, c, d)
        gain = np.where(legal, gain, 0)
        k = int(np.argmin(gain))
        if gain.flat[k] >= 0:
            break
        i, j = int(lo.flat[k]), int(hi.flat[k])
        tour = tour.copy()
        tour[i + 1 : j + 1] = tour[i + 1 : j + 1][::-1]
    return tour


def canonical_tour(tour: list[int]) -> list[int]:
    """The same closed tour, started at index 0 and turned so that its second index is the lower."""
    if not tour:
        return tour
    start = tour.index(0)
    tour = tour[start:] + tour[:start]
    if len(tour) > 2 and tour[1] > tour[-1]:
        tour = [tour[0]] + tour[1:][::-1]
    return tour


class GrownTours:
    """Grown tours of relay sets above ``GROW_FROM`` relays, with the tours of their prefixes kept."""

    def __init__(self, solve: Callable[[list[tuple[int, int]]], list[int]], max_bytes: int = MEMO_BYTES):
        self._solve = solve
        self._memo: OrderedDict[bytes, np.ndarray] = OrderedDict()
        self._bytes = 0
        self._max_bytes = max_bytes

    def tour(self, ids: Sequence[int], xs: Sequence[int], ys: Sequence[int]) -> list[int]:
        """A closed tour as column indices, from the lowest id and turned by id (``canonical_tour`` on
        the id ranks), so the same relays in other columns get the same cycle the same way round."""
        n = len(ids)
        if n <= GROW_FROM:
            raise ValueError(f"{n} relays: up to {GROW_FROM} a tour is solved whole")
        order = sorted(range(n), key=ids.__getitem__)
        keys = _prefix_keys([(ids[i], xs[i], ys[i]) for i in order])
        ox = np.asarray([xs[i] for i in order], dtype=np.int64)
        oy = np.asarray([ys[i] for i in order], dtype=np.int64)
        done = next((size for size in range(n, GROW_FROM - 1, -1) if keys[size - 1] in self._memo), None)
        if done is None:
            done = GROW_FROM
            tour = np.asarray(self._solve(list(zip(ox[:done].tolist(), oy[:done].tolist()))), dtype=np.int64)
            self._keep(keys[done - 1], tour)
        else:
            tour = self._memo[keys[done - 1]]
            self._memo.move_to_end(keys[done - 1])
        for new in range(done, n):
            tour = grow(tour, ox, oy, new)
            self._keep(keys[new], tour)
        return [order[i] for i in canonical_tour(tour.tolist())]

    def _keep(self, key: bytes, tour: np.ndarray) -> None:
        if key in self._memo:
            return
        self._memo[key] = tour
        self._bytes += tour.nbytes
        while self._bytes > self._max_bytes and len(self._memo) > 1:
            self._bytes -= self._memo.popitem(last=False)[1].nbytes


def _prefix_keys(relays: list[tuple[int, int, int]]) -> list[bytes]:
    """keys[m] identifies the first m + 1 relays (id, x, y) of the list, as a chained digest."""
    keys, key = [], b""
    for rid, x, y in relays:
        key = hashlib.blake2b(key + f"{rid},{x},{y};".encode(), digest_size=16).digest()
        keys.append(key)
    return keys
