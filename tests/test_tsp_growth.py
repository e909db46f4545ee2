"""tsp above GROW_FROM relays: tours grown relay by relay in id order, a pure function of the
relay set, so relays appearing one after another cost an insertion each, not a new search."""

from __future__ import annotations

import numpy as np
import pytest

from planners import make_planner
from planners.tsp import solve_tour, tour_length
from planners.tsp_growth import GROW_FROM, GrownTours
from simulator.episode import run_episode
from simulator.scenario import parse_scenario


def random_relays(n: int, seed: int, size: int = 100) -> tuple[list[int], list[int], list[int]]:
    rng = np.random.default_rng(seed)
    flat = rng.choice(size * size, size=n, replace=False)
    ids = [int(i) for i in rng.permutation(10 * n)[:n]]  # ids in no particular column order
    return ids, [int(c % size) for c in flat], [int(c // size) for c in flat]


class CountingSolve:
    def __init__(self):
        self.sizes: list[int] = []

    def __call__(self, cells):
        self.sizes.append(len(cells))
        return solve_tour(cells)


def grown(tours: GrownTours, ids, xs, ys) -> list[int]:
    """The tour as relay ids, exactly as the planner reads it (start and direction included)."""
    tour = tours.tour(ids, xs, ys)
    assert sorted(tour) == list(range(len(ids)))
    return [ids[c] for c in tour]


def test_a_grown_tour_depends_on_the_relay_set_only():
    ids, xs, ys = random_relays(150, seed=1)
    fresh = grown(GrownTours(solve_tour), ids, xs, ys)
    warmed = GrownTours(solve_tour)
    for cut in (140, 90, 149, 70):  # other sets first: prefixes, and sets that are not prefixes
        grown(warmed, ids[:cut], xs[:cut], ys[:cut])
        grown(warmed, ids[-cut:], xs[-cut:], ys[-cut:])
    assert grown(warmed, ids, xs, ys) == fresh
    for perm in range(8):  # the same relays in other columns: the same cycle, the same way round
        shuffled = np.random.default_rng(perm).permutation(150)  # (6 in 20 ran the other way, a review found)
        assert grown(GrownTours(solve_tour), *([v[i] for i in shuffled] for v in (ids, xs, ys))) == fresh


def test_relays_appearing_in_id_order_cost_one_insertion_each():
    ids, xs, ys = random_relays(120, seed=3)
    order = sorted(range(120), key=ids.__getitem__)
    ids, xs, ys = ([v[i] for i in order] for v in (ids, xs, ys))
    solve = CountingSolve()
    tours = GrownTours(solve)
    for n in range(GROW_FROM + 1, 121):
        grown(tours, ids[:n], xs[:n], ys[:n])
    assert solve.sizes == [GROW_FROM]  # one search, for the first GROW_FROM relays
    solve.sizes.clear()
    grown(tours, ids[1:], xs[1:], ys[1:])  # without the lowest id: the first GROW_FROM changed
    assert solve.sizes == [GROW_FROM]


def test_a_grown_tour_is_close_to_the_local_search():
    for seed, n in ((4, 100), (5, 300)):
        ids, xs, ys = random_relays(n, seed=seed)
        cells = list(zip(xs, ys))
        ours = tour_length(cells, GrownTours(solve_tour).tour(ids, xs, ys))
        searched = tour_length(cells, solve_tour(cells))
        assert ours <= 1.06 * searched, (n, ours, searched)  # measured 3-4.5 % longer


def test_the_prefix_memo_stays_within_its_bytes():
    ids, xs, ys = random_relays(200, seed=6)
    tours = GrownTours(solve_tour, max_bytes=20_000)
    again = GrownTours(solve_tour)
    assert tours.tour(ids, xs, ys) == again.tour(ids, xs, ys)
    assert tours._bytes <= 20_000 and sum(t.nbytes for t in tours._memo.values()) == tours._bytes


def appearing_world(total: int, late: int) -> dict:
    rng = np.random.default_rng(7)
    flat = rng.choice(40 * 40, size=total + 1, replace=False)
    cells = [[int(c % 40), int(c // 40)] for c in flat]
    clusters = [{"relay": c, "nodes": 1, "radius_m": 100, "active_from_s": 10.0 * max(0, i - (total - late)),
                 "traffic": {"profile": "constant", "rate": 0.02}} for i, c in enumerate(cells[1:])]
    return {"name": "appearing", "seed": 1, "horizon_s": 1800, "grid": {"size": 40, "cell_m": 100},
            "clusters": clusters, "relays": {"buffer_bits": 2_000_000}, "link": {"rate_bps": 250_000, "range_cells": 1.5},
            "mobile": {"platform": {"type": "uav", "speed_mps": 10, "altitude_m": 50}, "battery_j": 720_000,
                       "start": cells[0], "recharge_power_w": 800},
            "safe_spots": [cells[0]], "moves": ["north", "east", "south", "west", "hover"],
            "reward": {"data_threshold_bits": 50_000, "energy_threshold_j": 1300}}


def test_tsp_grows_its_tour_as_relays_appear_and_the_episode_is_reproducible():
    s = parse_scenario(appearing_world(total=GROW_FROM + 20, late=16))
    tsp = make_planner("tsp")
    solve = CountingSolve()
    tsp._grown._solve = solve
    first = run_episode(s, tsp, record=False)[1]
    assert solve.sizes == [GROW_FROM]  # 68 relays, then up to 84 as they appear: one search
    assert len(tsp._tours) > 10  # the relay sets the planner was asked about
    again = run_episode(s, make_planner("tsp"), record=False)[1]
    assert again == first and first["data_collected_bits"] > 0


@pytest.mark.parametrize("n", [12, 40, 80])  # exact, searched, grown
def test_the_planner_cycles_the_same_way_whatever_the_column_order(n):
    from simulator.observation import Observation

    ids, xs, ys = random_relays(n, seed=9)

    def observation(order) -> Observation:
        col = lambda v: [v[i] for i in order]  # noqa: E731
        return Observation.model_validate({
            "grid_size": 100, "cell_m": 100.0, "time_s": 0.0, "horizon_s": 3600.0, "slot_s": 10.0,
            "position": [0, 0], "energy_j": 1e5, "battery_j": 1e5, "move_energy_j": 100.0,
            "hover_energy_j": 100.0, "park_energy_j": 1.0, "link_rate_bps": 1e5, "range_cells": 0.0,
            "relays": {"id": col(ids), "x": col(xs), "y": col(ys), "buffered_bits": [0.0] * n,
                       "capacity_bits": [1e6] * n, "collected_bits": [0.0] * n,
                       "last_collected_s": [None] * n, "last_visited_s": [None] * n},
            "safe_spots": [[0, 0]], "allowed_moves": ["north", "east", "south", "west"]})

    def cycle(order) -> list[int]:
        pos = make_planner("tsp").tour_positions(observation(order))
        by_pos = sorted(pos, key=pos.get)
        start = by_pos.index(min(ids))
        return by_pos[start:] + by_pos[:start]

    same = cycle(range(n))
    for perm in range(6):  # grown: 6 in 20 column orders ran the other way round (a review found it);
        assert cycle(np.random.default_rng(perm).permutation(n)) == same  # searched: its start was column 0
