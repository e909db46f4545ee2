"""Streamed traffic: the arrivals, the relays and whole episodes do not depend on the chunk size.

Blocks are made small here (``BLOCK_DRAWS``) so that the tiny test worlds are cut into many
blocks; ``blocks_per_chunk`` then groups them differently without changing any draw.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from planners import make_planner
from simulator import traffic_blocks
from simulator.metrics import episode_metrics
from simulator.model import Simulation
from simulator.relays import RelayBank
from simulator.scenario import load_scenario
from simulator.trace import TRACE_FIELDS
from simulator.traffic import build_traffic
from tests.test_traffic import _expected_per_relay, _scenario

ROOT = Path(__file__).resolve().parent.parent
CHUNKS = (1, 3, 10**6)  # one block at a time, three, and the whole horizon at once


@pytest.fixture
def small_blocks(monkeypatch):
    monkeypatch.setattr(traffic_blocks, "BLOCK_DRAWS", 3_000)


def _arrivals(plan) -> tuple:
    return (plan.arrival_time.tolist(), plan.arrival_relay.tolist(), plan.arrival_node.tolist(),
            plan.arrival_node_energy_j.tolist())


def test_arrivals_do_not_depend_on_the_chunk_size(small_blocks):
    s = _scenario(migration=0.5, seed=2, late_s=30_000.0)
    plans = [build_traffic(s, blocks_per_chunk=c) for c in CHUNKS]
    assert plans[0].blocks > 20
    first = _arrivals(plans[0])
    assert len(first[0]) > 10_000
    for p in plans[1:]:
        assert _arrivals(p) == first


def test_counts_match_the_rate_integral_over_many_blocks(small_blocks):
    """Cutting the horizon into blocks keeps the process: memberships that start or end inside a
    block (migration, a late cluster) and those that span it, all at the right rate."""
    observed, expected = 0.0, 0.0
    for seed in range(4):
        plan = build_traffic(_scenario(1.0, seed, 30_000.0))
        assert plan.blocks > 20
        observed = observed + np.bincount(plan.arrival_relay, minlength=len(plan.relays))
        expected = expected + _expected_per_relay(plan)
        mine = plan.arrival_relay == 3
        assert (plan.arrival_time[mine] >= 30_000.0).all()
    z = (observed - expected) / np.sqrt(expected)
    assert (np.abs(z) < 4.5).all(), (observed, expected, z)


def _bank_state(bank: RelayBank) -> tuple:
    lat = np.concatenate(bank.latencies) if bank.latencies else np.zeros(0)
    return (list(bank.buffered), list(bank.collected), list(bank.dropped_count), bank.dropped_total_bits,
            list(bank.room), list(bank.head_taken), bank.received_packets().tolist(), lat.tolist(),
            bank.received_node_energy_j())


@pytest.mark.parametrize("world", range(3))
def test_relay_state_does_not_depend_on_the_chunk_size(small_blocks, world):
    """Random looks and collections; small buffers, so packets are dropped and carried over."""
    s = _scenario(migration=0.5, seed=world)
    s = s.model_copy(update={"relays": s.relays.model_copy(update={"buffer_bits": 40_000})})
    banks = [RelayBank(build_traffic(s, blocks_per_chunk=c)) for c in CHUNKS]
    rng = np.random.default_rng(world)
    t = 0.0
    for _ in range(60):
        t = min(t + float(rng.exponential(1800.0)), s.horizon_s)
        k, budget = int(rng.integers(len(s.clusters))), int(rng.integers(0, 60_000))
        for b in banks:
            b.sync(t)
            b.collect(k, budget, t)
        states = [_bank_state(b) for b in banks]
        assert states[1] == states[0] and states[2] == states[0]
    assert sum(banks[0].dropped_count) > 0 and len(np.concatenate(banks[0].latencies)) > 10
    assert len(banks[0].times) < len(banks[2].times)  # the one-block bank holds one block


def test_a_greedy_episode_does_not_depend_on_the_chunk_size(small_blocks):
    s = load_scenario(ROOT / "scenarios" / "diurnal.yaml")
    s = s.model_copy(update={"horizon_s": 6 * 3600.0})
    runs = []
    for c in CHUNKS:
        plan = build_traffic(s, blocks_per_chunk=c)
        sim = Simulation(s, make_planner("greedy"), plan=plan).run()
        columns = [getattr(sim.trace, name) for name in TRACE_FIELDS]
        runs.append((columns, [list(b) for b in sim.trace.buffered], episode_metrics(sim)))
    assert plan.blocks > 20
    assert runs[0][2]["data_collected_bits"] > 0
    assert runs[1] == runs[0] and runs[2] == runs[0]


def test_a_plan_streams_the_same_arrivals_to_every_bank(small_blocks):
    plan = build_traffic(_scenario(migration=0.5, seed=1))
    assert plan.blocks > 20
    first, second = RelayBank(plan), RelayBank(plan)
    for bank in (first, second):
        bank.sync(plan.horizon_s / 3)
        bank.collect(0, 10**6, plan.horizon_s / 3)
        bank.sync(plan.horizon_s)
    assert _bank_state(first) == _bank_state(second)


def test_a_plan_of_one_block_is_drawn_once():
    plan = build_traffic(_scenario(migration=0.5, seed=1))
    assert plan.blocks == 1
    assert next(plan.chunks()) is next(plan.chunks())  # an env reusing the world does not draw it again
