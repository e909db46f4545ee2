"""TSP: cycle a near-optimal tour over the relays.

The tour is solved with fast-tsp on the Manhattan distances between relay cells (exactly for up to
20 relays; single-threaded local search with a fixed time budget above that, which converges to the
same tour run after run on our instances) and cached per relay set, so it is re-solved exactly
when relays appear or vanish. The next stop follows the tour from the relay visited most recently,
read from the observation's ``last_visited_s``, so the planner is stateless.
While the relay in range still has data the node stays to empty it. It goes to the nearest safe
spot when the next leg plus the way back to a safe spot would not fit the energy left.
"""

from __future__ import annotations

from collections import OrderedDict

import fast_tsp
import numpy as np

from planners.base import Planner
from planners.greedy import dwell_or_none, go_recharge
from planners.navigation import affordable, head_for_relay, trip_slots
from simulator.observation import Decision, Observation

SOLVE_SECONDS = 0.2


def solve_tour(cells: list[tuple[int, int]], duration_s: float = SOLVE_SECONDS) -> list[int]:
    """A closed tour over ``cells`` as a list of indices, starting at 0, in canonical direction."""
    n = len(cells)
    if n <= 3:
        return list(range(n))
    pts = np.asarray(cells, dtype=np.int64)
    dists = np.abs(pts[:, None, :] - pts[None, :, :]).sum(axis=-1)
    if int(dists.max()) == 0:
        return list(range(n))
    tour = fast_tsp.find_tour(dists.tolist(), duration_seconds=duration_s, max_threads=1, stop_when_converged=True)
    start = tour.index(0)
    tour = tour[start:] + tour[:start]
    if tour[1] > tour[-1]:
        tour = [tour[0]] + tour[1:][::-1]
    return tour


def tour_length(cells: list[tuple[int, int]], tour: list[int]) -> int:
    return sum(
        abs(cells[a][0] - cells[b][0]) + abs(cells[a][1] - cells[b][1])
        for a, b in zip(tour, tour[1:] + tour[:1])
    )


class TSPPlanner(Planner):
    name = "tsp"
    description = "cycle a near-optimal tour over the relays (fast-tsp), recharging when needed"

    def __init__(self, cache_size: int = 256):
        self._tours: OrderedDict[tuple, dict[int, int]] = OrderedDict()
        self._cache_size = cache_size

    def tour_positions(self, obs: Observation) -> dict[int, int]:
        """Map relay id -> its position on the tour (cached per relay set)."""
        rel = obs.relays
        key = tuple(zip(rel.id, rel.x, rel.y))
        table = self._tours.get(key)
        if table is None:
            tour = solve_tour(list(zip(rel.x, rel.y)))
            table = {rel.id[i]: pos for pos, i in enumerate(tour)}
            self._tours[key] = table
            if len(self._tours) > self._cache_size:
                self._tours.popitem(last=False)
        else:
            self._tours.move_to_end(key)
        return table

    def next_stop(self, obs: Observation) -> int:
        """Column index of the relay the tour heads to next.

        Relays are taken least recently visited first and, among equals (never visited), in tour
        order after the relay visited last. Cycling the tour gives exactly that order, and a relay
        passed by on the way is deferred rather than skipped.
        """
        rel = obs.relays
        visited = [(t, i) for i, t in enumerate(rel.last_visited_s) if t is not None]
        if not visited:
            x, y = obs.position
            return min(range(len(rel.id)), key=lambda i: (abs(rel.x[i] - x) + abs(rel.y[i] - y), i))
        pos = self.tour_positions(obs)
        n = len(rel.id)
        anchor = pos[rel.id[max(visited)[1]]]
        last = rel.last_visited_s
        return min(
            range(n),
            key=lambda i: (-1.0 if last[i] is None else last[i], (pos[rel.id[i]] - anchor - 1) % n),
        )

    def decide(self, obs: Observation) -> Decision:
        if len(obs.relays) == 0:
            return go_recharge(obs)
        stay = dwell_or_none(obs)
        if stay is not None:
            return stay
        i = self.next_stop(obs)
        there, back = trip_slots(obs, i)
        if not affordable(obs, there + back):
            return go_recharge(obs)
        return head_for_relay(obs, i)
