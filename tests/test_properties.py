"""Invariants over random small worlds (hypothesis): exact data conservation, a battery that never
goes negative, buffers within capacity, and determinism by seed."""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planners import make_planner
from simulator.episode import run_episode
from simulator.scenario import parse_scenario
from tests.conftest import TINY, deep_update

traffic = st.one_of(
    st.builds(lambda r: {"profile": "constant", "rate": r}, st.floats(0.0, 0.2)),
    st.builds(
        lambda m, a, h: {"profile": "diurnal", "mean_rate": m, "amplitude": a, "peak_hour": h, "period_s": 1800.0},
        st.floats(0.0, 0.2), st.floats(0.0, 1.0), st.floats(0.0, 23.9),
    ),
    st.builds(
        lambda b, r, on, off: {"profile": "bursty", "base_rate": b, "burst_rate": r, "mean_on_s": on, "mean_off_s": off},
        st.floats(0.0, 0.02), st.floats(0.0, 0.5), st.floats(10.0, 300.0), st.floats(10.0, 600.0),
    ),
    st.builds(
        lambda a, b, interp: {"profile": "piecewise", "points": [[0.0, a], [300.0, b]], "interpolation": interp, "period_s": 900.0},
        st.floats(0.0, 0.2), st.floats(0.0, 0.2), st.sampled_from(["step", "linear"]),
    ),
)


@st.composite
def worlds(draw):
    m = draw(st.integers(3, 7))
    k = draw(st.integers(1, 4))
    clusters = [
        {
            "nodes": draw(st.integers(0, 8)),
            "radius_m": 60.0,
            "traffic": draw(traffic),
            "packet_bits": draw(st.sampled_from([256, 1000, 1024])),
            "active_from_s": 0.0 if i == 0 else draw(st.sampled_from([0.0, 200.0, 1000.0])),
        }
        for i in range(k)
    ]
    return deep_update(
        TINY,
        {
            "seed": draw(st.integers(0, 10_000)),
            "horizon_s": draw(st.sampled_from([400.0, 900.0])),
            "grid": {"size": m, "cell_m": 100.0},
            "clusters": clusters,
            "relays": {"buffer_bits": draw(st.sampled_from([3000, 20_000, 200_000]))},
            "link": {"rate_bps": draw(st.sampled_from([500.0, 5000.0])), "range_cells": draw(st.sampled_from([0.0, 1.0, 1.5, 2.0, 2.3]))},
            "mobile": {
                "battery_j": draw(st.sampled_from([4000.0, 30_000.0, 300_000.0])),
                "start": [0, 0],
                "recharge_power_w": 2000.0,
                "platform": draw(st.sampled_from([{"type": "uav"}, {"type": "ugv", "speed_mps": 5.0}])),
            },
            "safe_spots": [[0, 0], [m - 1, m - 1]],
            "migration": {"rate_per_node_per_h": draw(st.sampled_from([0.0, 30.0]))},
        },
    )


def check_invariants(sim, m) -> None:
    assert m["data_generated_bits"] == m["data_collected_bits"] + m["data_dropped_bits"] + m["data_buffered_bits"]
    for r in m["relays"]:
        assert r["generated_bits"] == r["collected_bits"] + r["dropped_bits"] + r["buffered_bits"]
    assert (sim.bank.buffered_bits <= sim.bank.capacity_bits).all()
    assert sim.energy_j >= 0.0
    assert all(e >= 0.0 for e in sim.trace.energy_j)
    assert 0.0 <= m["collection_ratio"] <= 1.0


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=worlds(), planner=st.sampled_from(["greedy", "tsp", "random"]))
def test_conservation_battery_and_determinism(data, planner):
    s = parse_scenario(data)
    sim, m = run_episode(s, make_planner(planner))
    check_invariants(sim, m)
    _, again = run_episode(s, make_planner(planner))
    assert again == m
    if planner != "random":
        assert not m["depleted"]  # the static planners keep a way home


@settings(max_examples=40, deadline=None)
@given(data=worlds(), moves=st.lists(st.sampled_from(["north", "east", "south", "west", "hover"]), min_size=1, max_size=40))
def test_invariants_hold_for_any_move_sequence(data, moves):
    from tests.conftest import Scripted

    s = parse_scenario(data)
    sim, m = run_episode(s, Scripted(moves * 50))
    check_invariants(sim, m)
    if m["depleted"]:
        assert sim.energy_j == 0.0 and m["end_time_s"] <= s.horizon_s


def test_a_move_onto_a_safe_spot_with_a_hair_too_little_energy_leaves_the_battery_at_zero():
    """Such a move is allowed (it ends on the charger), and the battery used to keep the difference:
    -5e-10 J with a 1 J move and 2.9999999995 J (a review found it). It is at zero now, and only
    the energy drawn is booked."""
    data = deep_update(TINY, {"grid": {"size": 5, "cell_m": 1.0}, "horizon_s": 6.0,
                              "mobile": {"platform": {"type": "ugv", "speed_mps": 0.5, "move_j_per_m": 1.0, "idle_w": 0.0},
                                         "battery_j": 2.9999999995, "start": [3, 0]},
                              "moves": ["north", "east", "south", "west"]})
    from tests.conftest import Scripted

    sim, m = run_episode(parse_scenario(data), Scripted(["west"] * 3))
    check_invariants(sim, m)
    assert sim.position == (0, 0) and not m["depleted"]
    assert m["final_energy_j"] == 0.0 and sim.energy_used_j == 2.9999999995
