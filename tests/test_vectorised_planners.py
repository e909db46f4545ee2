"""Greedy's relay choice and tsp's next stop on NumPy arrays (many relays) decide exactly as the
per-relay Python scans do: on random observations full of ties, and over a whole episode."""

from __future__ import annotations

import numpy as np
import pytest

import planners.greedy as greedy
import planners.tsp as tsp
from planners import make_planner
from planners.navigation import VECTOR_MIN_RELAYS, trip_arrays, trips_from
from simulator.episode import run_episode
from simulator.observation import Observation
from simulator.scenario import parse_scenario

SCALAR = 10**9  # a VECTOR_MIN_RELAYS no observation reaches: the Python scans


def random_observation(rng: np.random.Generator, k: int, grid: int | None = None, cells: np.ndarray | None = None,
                       ids: list[int] | None = None) -> Observation:
    """Random relays (or the given cells), positions, buffers full of ties, visits partly unknown."""
    grid = int(rng.integers(8, 40)) if grid is None else grid
    cells = rng.integers(0, grid, size=(k, 2)) if cells is None else cells
    buffered = rng.choice([0, 1024, 2048, 4096, 1_000_000], size=k).astype(float)  # many equal values
    times = rng.choice([10.0, 20.0, 30.0], size=k)
    visited = [None if rng.random() < rng.choice([0.0, 0.5, 1.0]) else float(t) for t in times]
    battery = 360_000.0
    return Observation.model_validate({
        "grid_size": grid, "cell_m": 100.0, "time_s": 1000.0, "horizon_s": 86_400.0, "slot_s": 10.0,
        "position": [int(v) for v in rng.integers(0, grid, size=2)],
        "energy_j": float(rng.choice([500.0, 20_000.0, battery])), "battery_j": battery,
        "move_energy_j": 1261.0, "hover_energy_j": 1680.0, "park_energy_j": 1.0, "rx_j_per_bit": 1e-8,
        "link_rate_bps": 250_000.0, "range_cells": float(rng.choice([0.0, 1.0, 1.5, 2.5])),
        "recharge_below": 1.0,
        "relays": {
            "id": list(range(k)) if ids is None else ids,
            "x": cells[:, 0].tolist(), "y": cells[:, 1].tolist(),
            "buffered_bits": buffered.tolist(), "capacity_bits": [2e6] * k,
            "collected_bits": [0.0] * k, "last_collected_s": [None] * k, "last_visited_s": visited,
        },
        "safe_spots": [[0, 0], [grid - 1, grid - 1]],
        "allowed_moves": ["north", "east", "south", "west"] if rng.random() < 0.3 else ["north", "east", "south", "west", "hover"],
    })


def both_ways(monkeypatch, module, call):
    """``call()`` on the NumPy path, then on the Python scans."""
    vector = call()
    monkeypatch.setattr(module, "VECTOR_MIN_RELAYS", SCALAR)
    scalar = call()
    monkeypatch.undo()
    return vector, scalar


def test_trip_arrays_equal_the_per_cell_lists():
    rng = np.random.default_rng(1)
    for _ in range(50):
        obs = random_observation(rng, int(rng.integers(1, 150)))
        steps, need = trip_arrays(obs)
        assert (steps.tolist(), need.tolist()) == trips_from(obs)


@pytest.mark.parametrize("k", [VECTOR_MIN_RELAYS, 100, 300])
def test_greedy_choice_is_the_same_on_arrays(monkeypatch, k):
    rng = np.random.default_rng(k)
    chosen = set()
    for _ in range(150):
        obs = random_observation(rng, k)
        vector, scalar = both_ways(monkeypatch, greedy, lambda: greedy.best_relay(obs))
        assert vector == scalar
        chosen.add(vector is None)
    assert chosen == {True, False}  # both outcomes were tried: a relay, and none (go recharge)


@pytest.mark.parametrize("k", [VECTOR_MIN_RELAYS, 150])
def test_tsp_next_stop_is_the_same_on_arrays(monkeypatch, k):
    rng = np.random.default_rng(k)
    planner = make_planner("tsp")
    cells = rng.integers(0, 30, size=(k, 2))  # one relay layout: one tour to solve
    ids = [int(i) for i in rng.permutation(3 * k)[:k]]  # ids apart from column indices
    for _ in range(60):
        obs = random_observation(rng, k, 30, cells, ids)
        vector, scalar = both_ways(monkeypatch, tsp, lambda: planner.next_stop(obs))
        assert vector == scalar


def many_relays_world() -> dict:
    return {
        "name": "many", "seed": 4, "horizon_s": 2 * 3600.0,
        "grid": {"size": 40, "cell_m": 100},
        "clusters": [{"count": 70, "nodes": 3, "radius_m": 150,
                      "traffic": {"profile": "diurnal", "mean_rate": 0.02, "amplitude": 0.8, "peak_hour": "random"}}],
        "relays": {"buffer_bits": 200_000}, "link": {"rate_bps": 250_000, "range_cells": 1.5},
        "mobile": {"platform": {"type": "uav", "speed_mps": 10, "altitude_m": 50}, "battery_j": 200_000,
                   "start": [20, 20], "recharge_power_w": 800},
        "safe_spots": [[20, 20], [5, 35]], "moves": ["north", "east", "south", "west", "hover"],
        "reward": {"data_threshold_bits": 50_000, "energy_threshold_j": 1300},
    }


@pytest.mark.parametrize("name,module", [("greedy", greedy), ("tsp", tsp)])
def test_a_whole_episode_with_many_relays_is_the_same(monkeypatch, name, module):
    s = parse_scenario(many_relays_world(), "many")
    assert s.relay_count >= VECTOR_MIN_RELAYS
    fast, _ = run_episode(s, make_planner(name))
    monkeypatch.setattr(module, "VECTOR_MIN_RELAYS", SCALAR)
    slow, _ = run_episode(s, make_planner(name))
    for column in ("time_s", "x", "y", "action", "bits", "relay", "target_x", "target_y"):
        assert getattr(fast.trace, column) == getattr(slow.trace, column), column
    assert sum(fast.trace.bits) > 0 and len(set(fast.trace.relay)) > 5  # it flew and collected
