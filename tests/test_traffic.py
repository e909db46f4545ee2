"""The generated traffic is the non-homogeneous Poisson process the model describes.

Counts are checked against the integral of each cluster's rate over the time its nodes belong to
it (z-scores of Poisson counts), and the time-of-day shape of a diurnal cluster with a chi-square
test. Thresholds are wide (|z| < 4.5, p > 1e-4): a correct generator fails them about once in
100,000 runs, one that thins against the wrong bound or loses a membership fails them every time.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from simulator.scenario import parse_scenario
from simulator.traffic import build_traffic
from tests.conftest import TINY, deep_update

DAY = 86_400.0
PROFILES = {
    "constant": {"profile": "constant", "rate": 0.01},
    "diurnal": {"profile": "diurnal", "mean_rate": 0.01, "amplitude": 0.9, "peak_hour": 15.0},
    "bursty": {"profile": "bursty", "base_rate": 0.001, "burst_rate": 0.08, "mean_on_s": 900.0, "mean_off_s": 5400.0},
    "piecewise": {"profile": "piecewise", "points": [[0.0, 0.002], [21600.0, 0.02], [64800.0, 0.004]],
                  "interpolation": "linear", "period_s": DAY},
}


def _scenario(migration: float = 0.0, seed: int = 0, late_s: float = 0.0):
    clusters = [{"relay": [i, 2], "nodes": 40, "radius_m": 50.0, "traffic": p,
                 "active_from_s": late_s if i == 3 else 0.0} for i, p in enumerate(PROFILES.values())]
    data = deep_update(TINY, {"seed": seed, "horizon_s": DAY, "migration": {"rate_per_node_per_h": migration}})
    data["clusters"] = clusters
    return parse_scenario(data, "traffic-test")


def _expected_per_relay(plan) -> np.ndarray:
    """Sum over memberships of the cluster's rate integrated over the membership's time span."""
    grid = np.linspace(0.0, plan.horizon_s, 200_001)
    cum = [np.concatenate([[0.0], np.cumsum((r.rate(grid[1:]) + r.rate(grid[:-1])) / 2 * np.diff(grid))])
           for r in plan.relays]
    expected = np.zeros(len(plan.relays))
    for node in range(plan.node_count):
        lo, hi = plan.switch_start[node], plan.switch_start[node + 1]
        edges = [plan.node_birth_s[node], *plan.switch_time[lo:hi], plan.horizon_s]
        for j, k in enumerate(plan.seq_cluster[plan.seq_start[node]:plan.seq_start[node + 1]]):
            a, b = min(edges[j], plan.horizon_s), edges[j + 1]
            expected[k] += np.interp(b, grid, cum[k]) - np.interp(a, grid, cum[k])
    return expected


@pytest.mark.parametrize("migration,late_s", [(0.0, 0.0), (0.5, 0.0), (0.5, 30_000.0)])
def test_arrival_counts_match_the_rate_integral(migration, late_s):
    observed, expected = 0.0, 0.0
    for seed in range(6):
        plan = build_traffic(_scenario(migration, seed, late_s))
        counts = np.bincount(plan.arrival_relay, minlength=len(plan.relays))
        observed = observed + counts
        expected = expected + _expected_per_relay(plan)
        assert (np.diff(plan.arrival_time[plan.arrival_relay == 0]) >= 0).all()  # each relay in time order
        if late_s:
            assert (plan.arrival_time[plan.arrival_relay == 3] >= late_s).all()
    z = (observed - expected) / np.sqrt(expected)
    assert (np.abs(z) < 4.5).all(), (observed, expected, z)


def test_every_arrival_goes_to_the_cluster_its_node_is_in_at_that_time():
    plan = build_traffic(_scenario(migration=2.0, seed=1))
    assert plan.migrations > 100
    for i in np.random.default_rng(0).choice(len(plan.arrival_time), size=300, replace=False):
        assert plan.arrival_relay[i] == plan.cluster_of(int(plan.arrival_node[i]), float(plan.arrival_time[i]))


def test_diurnal_time_of_day_follows_the_profile():
    plans = [build_traffic(_scenario(seed=s)) for s in range(3)]
    times = np.concatenate([p.arrival_time[p.arrival_relay == 1] for p in plans])
    hours = np.arange(25) * 3600.0
    observed = np.histogram(times, bins=hours)[0]
    p = PROFILES["diurnal"]
    t = np.linspace(0, DAY, 86_401)
    rate = p["mean_rate"] * (1 + p["amplitude"] * np.cos(2 * np.pi * (t - p["peak_hour"] * 3600.0) / DAY))
    per_hour = np.add.reduceat(rate[:-1], np.arange(0, 86_400, 3600))
    expected = per_hour / per_hour.sum() * observed.sum()
    assert abs(int(observed.argmax()) - 15) <= 1
    assert stats.chisquare(observed, expected).pvalue > 1e-4


def test_same_seed_same_traffic_other_seed_other_traffic():
    a, b, c = (build_traffic(_scenario(0.5, s)) for s in (4, 4, 5))
    assert np.array_equal(a.arrival_time, b.arrival_time) and np.array_equal(a.arrival_node, b.arrival_node)
    assert not (len(a.arrival_time) == len(c.arrival_time) and np.array_equal(a.arrival_time, c.arrival_time))


def test_a_migration_goes_to_another_cluster_chosen_uniformly():
    plan = build_traffic(_scenario(migration=2.0, seed=3))
    moves = np.zeros((4, 4), dtype=np.int64)
    for node in range(plan.node_count):
        path = plan.seq_cluster[plan.seq_start[node]:plan.seq_start[node + 1]]
        np.add.at(moves, (path[:-1], path[1:]), 1)
    assert plan.migrations == moves.sum() > 1000
    assert np.diag(moves).sum() == 0  # never to the cluster it is in
    for row in range(4):
        others = np.delete(moves[row], row)
        assert stats.chisquare(others).pvalue > 1e-4, moves


def test_a_periodic_table_may_close_at_its_period_with_linear_interpolation_only():
    from simulator.scenario import ScenarioError

    def world(interpolation: str) -> dict:
        ramp = {"profile": "piecewise", "points": [[0.0, 0.01], [43200.0, 1.0], [86400.0, 0.01]],
                "interpolation": interpolation, "period_s": 86400.0}
        return deep_update(TINY, {"clusters": [{**TINY["clusters"][0], "traffic": ramp}]})

    parse_scenario(world("linear"))  # up and back down over the day: the closing point is used
    with pytest.raises(ScenarioError, match=r"points\[2\]: time 86400 s is not before period_s"):
        parse_scenario(world("step"))  # a step table never reads a point at its period
