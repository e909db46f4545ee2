"""TSP: cycle a near-optimal tour over the relays.

The tour is solved on the Manhattan distances between relay cells: exactly by fast-tsp for up to
20 relays (Held-Karp), and above that by our own iterated local search (2-opt and Or-opt moves,
best improvement, with double-bridge kicks from a fixed-seed generator) bounded by a count of
kicks and of distance-matrix cells evaluated, never by wall time, so the tour is the same on any
machine under any load. It is cached per relay set, so it is re-solved exactly when relays appear
or vanish; above ``GROW_FROM`` (64) relays it is grown relay by relay instead
(``planners.tsp_growth``), so that relays appearing one after another do not each cost a search.
The next stop follows the tour from the relay visited most recently, read from the observation's
``last_visited_s``, so the planner is stateless.
While the relay in range still has data the node stays to empty it. It goes to the nearest safe
spot when the next leg plus the way back to a safe spot would not fit the energy left.
"""

from __future__ import annotations

from collections import OrderedDict

import fast_tsp
import numpy as np

from planners.base import Planner
from planners.greedy import dwell_or_none, go_recharge
from planners.navigation import VECTOR_MIN_RELAYS, affordable, head_for_relay, layout, trip_slots
from planners.tsp_growth import GROW_FROM, GrownTours, canonical_tour
from simulator.observation import Decision, Observation

EXACT_MAX = 20  # fast-tsp solves up to this many relays exactly
SOLVE_SECONDS = 0.2  # fast-tsp's argument; unused by its exact solver (<= EXACT_MAX relays)
KICKS = 300  # double-bridge perturbations of the local search (matches fast-tsp on large.yaml)
LOCAL_WINDOW = 30  # every other kick cuts within this many positions
MAX_CELLS = 200_000_000  # distance-matrix cells the local search may evaluate (~3 s at 1,000 relays)


_MASK = (1 << 64) - 1


class _SplitMix64:
    """A tiny fixed pseudo-random stream (Steele, Lea, Flood 2014): the kicks are the same on any
    NumPy version, which NumPy's own generators do not promise."""

    def __init__(self, seed: int):
        self.state = seed & _MASK

    def below(self, m: int) -> int:
        self.state = (self.state + 0x9E3779B97F4A7C15) & _MASK
        z = self.state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
        return (z ^ (z >> 31)) % m

    def three_cuts(self, top: int) -> tuple[int, int, int]:
        """Three distinct sorted integers in 1..top."""
        picks: list[int] = []
        while len(picks) < 3:
            c = 1 + self.below(top)
            if c not in picks:
                picks.append(c)
        a, b, c = sorted(picks)
        return a, b, c


def nearest_neighbour_tour(d: np.ndarray) -> list[int]:
    """From relay 0, always on to the nearest relay not yet visited (ties: the lowest index)."""
    n = len(d)
    free = np.ones(n, dtype=bool)
    tour, here = [0], 0
    free[0] = False
    for _ in range(n - 1):
        row = np.where(free, d[here], np.iinfo(np.int64).max)
        here = int(np.argmin(row))
        free[here] = False
        tour.append(here)
    return tour


class _LocalSearch:
    """Iterated local search over a symmetric integer distance matrix, deterministic.

    Moves are taken best-first (ties: the lowest index), so every step is a pure function of the
    tour; kicks alternate a double bridge anywhere and one within 30 positions, drawn from a
    SplitMix64 stream seeded with ``n``; a kicked tour replaces the best when it is no longer.
    """

    def __init__(self, d: np.ndarray, max_cells: int = MAX_CELLS):
        self.d = d
        self.n = n = len(d)
        self.left = max_cells
        i, j = np.triu_indices(n, 2)
        keep = ~((i == 0) & (j == n - 1))  # the two edges of a 2-opt move must not touch
        self.pi, self.pj = i[keep], j[keep]

    def cost(self, t: np.ndarray) -> int:
        return int(self.d[t, np.roll(t, -1)].sum())

    def _charge(self, cells: int) -> bool:
        self.left -= cells
        return self.left >= 0

    def two_opt(self, t: np.ndarray) -> np.ndarray | None:
        d, pi, pj = self.d, self.pi, self.pj
        if not self._charge(4 * len(pi)):
            return None
        a, b = t, np.roll(t, -1)
        gain = d[a[pi], a[pj]] + d[b[pi], b[pj]] - d[a[pi], b[pi]] - d[a[pj], b[pj]]
        k = int(np.argmin(gain))
        if gain[k] >= 0:
            return None
        i, j = int(pi[k]), int(pj[k])
        t = t.copy()
        t[i + 1 : j + 1] = t[i + 1 : j + 1][::-1]
        return t

    def or_opt(self, t: np.ndarray) -> np.ndarray | None:
        """Move a run of 1 to 3 relays elsewhere in the tour, either way round."""
        d, n = self.d, self.n
        pos = np.arange(n)
        best_delta, best = 0, None
        for length in (1, 2, 3):
            if length > n - 3 or not self._charge(4 * n * n):
                break
            s0, se = t, t[(pos + length - 1) % n]  # the run starting at position i
            p, q = t[(pos - 1) % n], t[(pos + length) % n]
            removed = d[p, s0] + d[se, q] - d[p, q]
            u, v = t, t[(pos + 1) % n]  # inserted between positions j and j + 1
            base = d[u, v][None, :]
            off = (pos[None, :] - pos[:, None]) % n  # j - i: the edge may not touch the run
            bad = (off >= n - 1) | (off <= length - 1)
            for flip, ins in (
                (False, d[u[None, :], s0[:, None]] + d[se[:, None], v[None, :]] - base),
                (True, d[u[None, :], se[:, None]] + d[s0[:, None], v[None, :]] - base),
            ):
                delta = np.where(bad, 0, ins - removed[:, None])
                k = int(np.argmin(delta))
                if delta.flat[k] < best_delta:
                    best_delta, best = int(delta.flat[k]), (k // n, k % n, length, flip)
        if best is None:
            return None
        i, j, length, flip = best
        run = [int(t[(i + m) % n]) for m in range(length)]
        if flip:
            run.reverse()
        rest = [int(t[(i + length + m) % n]) for m in range(n - length)]
        at = rest.index(int(t[j])) + 1
        return np.asarray(rest[:at] + run + rest[at:], dtype=np.int64)

    def descend(self, t: np.ndarray) -> np.ndarray:
        while True:
            nxt = self.two_opt(t)
            if nxt is None:
                nxt = self.or_opt(t)
            if nxt is None:
                return t
            t = nxt

    def solve(self, start: list[int], kicks: int = KICKS) -> list[int]:
        n = self.n
        rng = _SplitMix64(n)  # fixed: the same cells give the same tour
        best = self.descend(np.asarray(start, dtype=np.int64))
        best_cost = self.cost(best)
        for k in range(kicks):
            if self.left <= 0:
                break
            if k % 2 == 0:
                rot = best
                a, b, c = rng.three_cuts(n - 1)
            else:
                rot = np.roll(best, -rng.below(n))
                a, b, c = rng.three_cuts(min(n - 1, LOCAL_WINDOW))
            t = self.descend(np.concatenate([rot[:a], rot[b:c], rot[a:b], rot[c:]]))
            cost = self.cost(t)
            if cost <= best_cost:
                best, best_cost = t, cost
        return best.tolist()


def solve_tour(cells: list[tuple[int, int]], duration_s: float = SOLVE_SECONDS) -> list[int]:
    """A closed tour over ``cells`` as a list of indices, starting at 0, in canonical direction.

    Deterministic: the same cells give the same tour on any machine and under any load.
    """
    return canonical_tour(_solve(cells, duration_s))


def _solve(cells: list[tuple[int, int]], duration_s: float = SOLVE_SECONDS) -> list[int]:
    n = len(cells)
    if n <= 3:
        return list(range(n))
    pts = np.asarray(cells, dtype=np.int64)
    dists = np.abs(pts[:, None, :] - pts[None, :, :]).sum(axis=-1)
    if int(dists.max()) == 0:
        return list(range(n))
    if n <= EXACT_MAX:
        tour = fast_tsp.find_tour(dists.tolist(), duration_seconds=duration_s, max_threads=1, stop_when_converged=True)
    else:
        tour = _LocalSearch(dists).solve(nearest_neighbour_tour(dists))
    return tour


def tour_length(cells: list[tuple[int, int]], tour: list[int]) -> int:
    return sum(
        abs(cells[a][0] - cells[b][0]) + abs(cells[a][1] - cells[b][1])
        for a, b in zip(tour, tour[1:] + tour[:1])
    )


class TSPPlanner(Planner):
    name = "tsp"
    description = "cycle a near-optimal tour over the relays (exact or deterministic local search), recharging when needed"
    keeps_observations = False  # (it keeps the relay columns by identity only, to tell a layout)

    def __init__(self, cache_size: int = 256):
        # relay set -> (relay id -> tour position, the tour positions in column order)
        self._tours: OrderedDict[tuple, tuple[dict[int, int], np.ndarray]] = OrderedDict()
        self._cache_size = cache_size
        self._grown = GrownTours(solve_tour)  # tours above GROW_FROM relays, with their prefixes
        self._last: tuple = (None, None, None, None)  # the id, x and y lists last seen, and their entry

    def _tour_entry(self, obs: Observation) -> tuple[dict[int, int], np.ndarray]:
        rel = obs.relays
        last = self._last
        if rel.id is last[0] and rel.x is last[1] and rel.y is last[2]:  # the simulator's same columns
            return last[3]
        key = tuple(zip(rel.id, rel.x, rel.y))
        entry = self._tours.get(key)
        if entry is None:
            if len(rel.id) > GROW_FROM:
                tour = self._grown.tour(rel.id, rel.x, rel.y)
            else:  # solved in id order (the simulator's column order), so any column order gets this tour
                by_id = sorted(range(len(rel.id)), key=rel.id.__getitem__)
                tour = [by_id[i] for i in solve_tour([(rel.x[c], rel.y[c]) for c in by_id])]
            table = {rel.id[i]: pos for pos, i in enumerate(tour)}
            entry = self._tours[key] = (table, np.array([table[r] for r in rel.id], dtype=np.int64))
            if len(self._tours) > self._cache_size:
                self._tours.popitem(last=False)
        else:
            self._tours.move_to_end(key)
        self._last = (rel.id, rel.x, rel.y, entry)
        return entry

    def tour_positions(self, obs: Observation) -> dict[int, int]:
        """Map relay id -> its position on the tour (cached per relay set)."""
        return self._tour_entry(obs)[0]

    def next_stop(self, obs: Observation) -> int:
        """Column index of the relay the tour heads to next.

        Relays are taken least recently visited first and, among equals (never visited), in tour
        order after the relay visited first. Cycling the tour gives exactly that order, and a relay
        passed by on the way is deferred rather than skipped. (The anchor is the first relay
        visited, which never moves: anchored at the relay visited last, a relay passed by on the
        way could turn the tour round, and on large.yaml seed 9 the node flew back and forth
        between two such relays all day.) From ``VECTOR_MIN_RELAYS`` relays on, the same choice
        is made on NumPy arrays.
        """
        rel = obs.relays
        n = len(rel.id)
        if n >= VECTOR_MIN_RELAYS:
            return self._next_stop_arrays(obs)
        visited = [(t, i) for i, t in enumerate(rel.last_visited_s) if t is not None]
        if not visited:
            x, y = obs.position
            return min(range(n), key=lambda i: (abs(rel.x[i] - x) + abs(rel.y[i] - y), i))
        pos = self.tour_positions(obs)
        anchor = pos[rel.id[min(visited)[1]]]
        last = rel.last_visited_s
        return min(
            range(n),
            key=lambda i: (-1.0 if last[i] is None else last[i], (pos[rel.id[i]] - anchor - 1) % n),
        )

    def _next_stop_arrays(self, obs: Observation) -> int:
        rel = obs.relays
        last = np.array(rel.last_visited_s, dtype=np.float64)  # None -> NaN
        never = np.isnan(last)
        if never.all():
            x, y = obs.position
            xs, ys = np.asarray(rel.x, dtype=np.int64), np.asarray(rel.y, dtype=np.int64)
            return int(np.argmin(np.abs(xs - x) + np.abs(ys - y)))  # the first of the nearest
        first_visited = int(np.argmin(np.where(never, np.inf, last)))  # earliest; ties: lowest index
        pos = self._tour_entry(obs)[1]
        when = np.where(never, -1.0, last)
        ahead = (pos - pos[first_visited] - 1) % len(pos)
        ties = np.flatnonzero(when == when.min())
        return int(ties[np.argmin(ahead[ties])])  # tour positions are distinct: no second tie

    def decide(self, obs: Observation) -> Decision:
        if len(obs.relays) == 0:
            return go_recharge(obs)
        geo = layout(obs)
        stay = dwell_or_none(obs, geo)
        if stay is not None:
            return stay
        i = self.next_stop(obs)
        there, back = trip_slots(obs, i)
        if not affordable(obs, there + back):
            return go_recharge(obs)
        return head_for_relay(obs, i, geo)
