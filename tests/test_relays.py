"""The relay bank's bulk sync (long gaps, heavy traffic: vectorised over the relays) gives exactly the
state of the packet-by-packet loop."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from planners.dqn.worlds import random_world
from simulator import relays
from simulator.relays import RelayBank
from simulator.traffic import build_traffic


def _state(bank: RelayBank) -> tuple:
    lat = np.concatenate(bank.latencies) if bank.latencies else np.zeros(0)
    return (bank.buffered, bank.collected, bank.dropped_count, bank.dropped_total_bits, bank.room, bank.next_idx,
            bank.head_idx, bank.head_taken, bank.dropped.tolist(), lat.tolist())


@settings(max_examples=25, deadline=None)
@given(world=st.integers(0, 2**31 - 1), steps=st.lists(st.floats(1.0, 4 * 3600.0), min_size=1, max_size=12),
       budget=st.integers(0, 3_000_000))
def test_bulk_sync_equals_the_packet_loop(world, steps, budget):
    """Long and short gaps between looks, each look followed by a collection at one relay."""
    scenario = random_world(np.random.default_rng(world), horizon_s=6 * 3600.0)
    plan = build_traffic(scenario)
    bulk, loop = RelayBank(plan), RelayBank(plan)
    t = 0.0
    for i, dt in enumerate(steps):
        t = min(t + dt, plan.horizon_s)
        bulk.sync(t)
        saved = relays.BULK_SYNC, relays.LIST_COST_SYNCS
        relays.BULK_SYNC, relays.LIST_COST_SYNCS = 10**12, 10**12  # the loop only, on lists
        try:
            loop.sync(t)
        finally:
            relays.BULK_SYNC, relays.LIST_COST_SYNCS = saved
        k = i % bulk.count
        assert bulk.collect(k, budget, t) == loop.collect(k, budget, t)
        assert _state(bulk) == _state(loop)
    generated = bulk.generated_bits()
    assert (generated == bulk.collected_bits + bulk.dropped_bits + bulk.buffered_bits).all()


def test_a_late_first_look_takes_the_bulk_path_and_fills_buffers():
    scenario = random_world(np.random.default_rng(3), horizon_s=12 * 3600.0)
    plan = build_traffic(scenario)
    bank = RelayBank(plan)
    bank.sync(plan.horizon_s)
    assert len(plan.arrival_time) > relays.BULK_SYNC  # the bulk path ran
    assert bank.received_packets().sum() == len(plan.arrival_time)
    assert all(b <= c for b, c in zip(bank.buffered, bank.capacity_bits.tolist()))


def test_heavy_traffic_stays_vectorised_and_light_traffic_loops():
    """Lists of a chunk are made only when syncs are light and frequent enough to repay them."""
    scenario = random_world(np.random.default_rng(5), horizon_s=6 * 3600.0)
    plan = build_traffic(scenario)
    light, heavy = RelayBank(plan), RelayBank(plan)
    light.sync(1.0)
    light.sync(2.0)
    heavy.sync(plan.horizon_s / 2)
    heavy.sync(plan.horizon_s)
    assert light._arrival_time is not None and heavy._arrival_time is None
    assert heavy.received_packets().sum() == len(plan.arrival_time)
