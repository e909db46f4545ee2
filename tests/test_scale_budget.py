"""The work budget admits the city (a million nodes, streamed traffic) and still refuses, up front,
what would hold too much at once: nodes beyond the limit, or buffers of tiny packets whose arrival
times would all be kept."""

from __future__ import annotations

from pathlib import Path

import pytest

from simulator.budget import DEFAULT_LIMITS, BudgetError, estimate
from simulator.scenario import load_scenario, parse_scenario
from tests.conftest import TINY, deep_update

ROOT = Path(__file__).resolve().parent.parent


def test_city_is_within_the_budget_and_is_what_it_says():
    s = load_scenario(ROOT / "scenarios" / "city.yaml")
    w = estimate(s)
    assert w.nodes == 1_000_000 and w.relays == 500 and s.grid.size == 200 and s.horizon_s == 86_400
    assert abs(w.packets - 86.4e6) < 1e3  # a mean of 0.001 packets/s per node for a day
    assert w.draws < DEFAULT_LIMITS.max_packets and w.held < DEFAULT_LIMITS.max_held_packets


def test_buffers_of_tiny_packets_are_refused_naming_the_buffer():
    data = deep_update(TINY, {"horizon_s": 86_400.0, "relays": {"buffer_bits": 10**12}})
    for c in data["clusters"]:
        c.update(packet_bits=1, nodes=20_000, traffic={"profile": "constant", "rate": 100.0})
    with pytest.raises(BudgetError) as err:
        parse_scenario(data, "tiny-packets")
    assert "buffer_bits" in str(err.value) and "arrival times are kept" in str(err.value)
    assert err.value.work.held > DEFAULT_LIMITS.max_held_packets


def test_more_nodes_than_the_limit_are_refused_before_anything_is_drawn():
    data = deep_update(TINY, {})
    data["clusters"] = [{"count": 16, "nodes": 100_000, "radius_m": 50.0, "traffic": {"profile": "constant", "rate": 0.0}}]
    with pytest.raises(BudgetError, match=r"clusters\[0\]\.nodes: 1\.6e\+06 IoT nodes"):
        parse_scenario(data, "crowd")


def test_many_migrations_among_few_relays_are_refused_naming_the_rate():
    """migrations x relays allowed 10^7 migrations between two relays: 77 s and 2.8 GB of set-up for
    an episode without a packet (a review found it). The migrations alone are bounded now."""
    data = deep_update(TINY, {"horizon_s": 900.0, "migration": {"rate_per_node_per_h": 49.9}})
    for c in data["clusters"]:
        c.update(nodes=100_000, traffic={"profile": "constant", "rate": 0.0})
    with pytest.raises(BudgetError, match=r"migration\.rate_per_node_per_h: about .* migrations \(nodes x rate"):
        parse_scenario(data, "restless")
    data["migration"]["rate_per_node_per_h"] = 0.05  # 2.5e3 migrations: fine
    assert estimate(parse_scenario(data, "calm")).migrations < DEFAULT_LIMITS.max_migrations
