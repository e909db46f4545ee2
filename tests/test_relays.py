"""The relay bank's bulk sync (long gaps, heavy traffic: vectorised over the relays) gives exactly the
state of the packet-by-packet loop."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from planners.dqn.worlds import random_world
from simulator import relays, traffic_blocks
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


def _reference_bank(plan, looks):
    """A plain FIFO per relay, fed one packet at a time in time order (tail drop of whole packets):
    the buffers, drops, collections and latencies the bank must reproduce."""
    from collections import deque

    pkt = [r.packet_bits for r in plan.relays]
    cap = [r.buffer_bits for r in plan.relays]
    order = np.argsort(plan.arrival_time, kind="stable")
    arrivals = list(zip(plan.arrival_time[order].tolist(), plan.arrival_relay[order].tolist()))
    held = [deque() for _ in pkt]
    buffered, collected, dropped, head = [0] * len(pkt), [0] * len(pkt), [0] * len(pkt), [0] * len(pkt)
    latencies, a = [], 0
    for t, k, budget in looks:
        while a < len(arrivals) and arrivals[a][0] <= t:
            at, r = arrivals[a]
            if buffered[r] + pkt[r] <= cap[r]:
                held[r].append(at)
                buffered[r] += pkt[r]
            else:
                dropped[r] += 1
            a += 1
        take = min(budget, buffered[k])
        done = head[k] + take
        for _ in range(done // pkt[k]):
            latencies.append(t - held[k].popleft())
        head[k] = done % pkt[k]
        buffered[k] -= take
        collected[k] += take
    return buffered, collected, dropped, latencies


@settings(max_examples=25, deadline=None)
@given(world=st.integers(0, 2**31 - 1), gaps=st.lists(st.floats(0.5, 600.0), min_size=1, max_size=120),
       budget=st.integers(0, 400_000))
def test_light_syncs_equal_a_packet_by_packet_fifo(world, gaps, budget):
    """Frequent looks (the per-relay counting path on lists), against an independent FIFO model."""
    scenario = random_world(np.random.default_rng(world), horizon_s=6 * 3600.0)
    plan = build_traffic(scenario)
    bank = RelayBank(plan)
    looks, t = [], 0.0
    for i, dt in enumerate(gaps):
        t = min(t + dt, plan.horizon_s)
        looks.append((t, i % bank.count, budget))
    for t, k, b in looks:
        bank.sync(t)
        bank.collect(k, b, t)
    buffered, collected, dropped, latencies = _reference_bank(plan, looks)
    assert bank.buffered == buffered and bank.collected == collected and bank.dropped_count == dropped
    got = np.concatenate(bank.latencies).tolist() if bank.latencies else []
    assert got == latencies


def test_filling_buffers_under_frequent_looks_equal_the_fifo():
    """Buffers that fill between looks (drops on the counting path), on worlds that have them."""
    drops = listed = 0
    for world in range(12):
        scenario = random_world(np.random.default_rng(world), horizon_s=6 * 3600.0)
        plan = build_traffic(scenario)
        bank = RelayBank(plan)
        looks = [(300.0 * (i + 1), i % bank.count, 100_000) for i in range(70)]
        for t, k, b in looks:
            bank.sync(t)
            bank.collect(k, b, t)
        listed += bank._arrival_time is not None  # the per-relay counting path ran
        buffered, collected, dropped, latencies = _reference_bank(plan, looks)
        assert bank.buffered == buffered and bank.collected == collected and bank.dropped_count == dropped
        assert np.concatenate(bank.latencies).tolist() == latencies
        drops += sum(dropped) if bank._arrival_time is not None else 0
    assert listed > 0 and drops > 0


def test_banks_of_one_plan_share_its_lists_and_give_a_fresh_plans_numbers():
    """A plan reused by later episodes (a training world) keeps its time-order lists on the chunk:
    a later bank finds them made and ends in the state of a bank on a freshly built plan."""
    scenario = random_world(np.random.default_rng(5), horizon_s=6 * 3600.0)
    plan = build_traffic(scenario)
    first = RelayBank(plan)
    first.sync(1.0)
    first.sync(2.0)
    assert first._arrival_time is not None
    later, fresh = RelayBank(plan), RelayBank(build_traffic(scenario))
    assert later._arrival_time is first._arrival_time and fresh._arrival_time is None
    t = 0.0
    for i in range(200):
        t += 7.0
        for bank in (later, fresh):
            bank.sync(t)
            bank.collect(i % bank.count, 40_000, t)
        assert _state(later) == _state(fresh)


def _stepped_and_plain(world: int, step: float, small_blocks: bool) -> tuple[RelayBank, RelayBank, float]:
    """A bank with a step and one without, on the same plan; every world's banks get the step,
    whatever its K, and small blocks cut the traffic into many chunks."""
    saved = traffic_blocks.BLOCK_DRAWS, relays.STEPPED_MAX_RELAYS
    traffic_blocks.BLOCK_DRAWS = 3_000 if small_blocks else saved[0]
    relays.STEPPED_MAX_RELAYS = 10**6
    try:
        plan = build_traffic(random_world(np.random.default_rng(world), horizon_s=6 * 3600.0))
        return RelayBank(plan, step_s=step), RelayBank(plan), plan.horizon_s
    finally:
        traffic_blocks.BLOCK_DRAWS, relays.STEPPED_MAX_RELAYS = saved


def _read_a_table_row(bank: RelayBank, row: int, table: list) -> bool:
    """Did the last sync read a row of the step table: the next row of the table it had, or the
    first row of a new one (a new chunk also replaces the table, with none read)?"""
    return bank._step_at == row + 1 if bank._step_times is table else bank._step_at == 1


@settings(max_examples=30, deadline=None)
@given(world=st.integers(0, 2**31 - 1), step=st.floats(2.0, 200.0), budget=st.integers(0, 400_000),
       small_blocks=st.booleans(), window=st.sampled_from([1, 3, relays.STEPPED_WINDOW]),
       moves=st.lists(st.tuples(st.integers(0, 199), st.sampled_from(["jump", "back", "table"]), st.floats(0.1, 3600.0)),
                      max_size=12))
def test_stepped_intake_equals_the_unstepped_bank(world, step, budget, small_blocks, window, moves):
    """Syncs a step apart (the model's slots) read the table made ahead. Between them: jumps off
    the steps (a recharge), syncs back in time (nothing to take in) and jumps that land on a
    later time of the table; chunk ends on the way. After every sync and collection the state is
    that of a bank without a step, also when the tables' search windows start too small (the
    tables stop short and the windows grow)."""
    stepped, plain, horizon = _stepped_and_plain(world, step, small_blocks)
    stepped._window = window
    special = {i: (kind, dt) for i, kind, dt in moves}
    t, table_syncs = 0.0, 0
    for i in range(600):
        kind, dt = special.get(i, ("step", 0.0))
        if kind == "step":
            t += step
        elif kind == "jump":
            t += dt
        elif kind == "back":
            t = max(0.0, t - dt)
        else:  # a later time of the table, skipping some steps
            t += step
            t += step
        if t > horizon:
            break
        before, row, table = _state(plain), stepped._step_at, stepped._step_times
        for bank in (stepped, plain):
            bank.sync(t)
        table_syncs += _read_a_table_row(stepped, row, table)
        assert _state(stepped) == _state(plain)
        if kind == "back":  # every arrival up to t was in already
            assert _state(plain) == before
        for bank in (stepped, plain):
            bank.collect(i % bank.count, budget, t)
        assert _state(stepped) == _state(plain)
    assert table_syncs > 0
    assert stepped.received_packets().tolist() == plain.received_packets().tolist()
    assert stepped.received_node_energy_j() == plain.received_node_energy_j()


def test_the_stepped_intake_drops_as_the_unstepped_bank_on_filling_buffers():
    drops = table_syncs = 0
    for world in range(12):
        stepped, plain, _ = _stepped_and_plain(world, 60.0, small_blocks=world % 2 == 1)
        if world % 3 == 0:  # a search window of one arrival: short tables, and the window grows
            stepped._window = 1
        t = 0.0
        for i in range(300):
            t += 60.0
            before, row, table = sum(stepped.dropped_count), stepped._step_at, stepped._step_times
            for bank in (stepped, plain):
                bank.sync(t)
            if _read_a_table_row(stepped, row, table):
                table_syncs += 1
                drops += sum(stepped.dropped_count) - before
            if i % 5 == 0:
                for bank in (stepped, plain):
                    bank.collect(i % bank.count, 50_000, t)
            assert _state(stepped) == _state(plain)
        if world % 3 == 0:
            assert stepped._window > 1
    assert table_syncs > 1000 and drops > 0


@settings(max_examples=20, deadline=None)
@given(world=st.integers(0, 2**31 - 1), budget=st.integers(1, 400_000), small_blocks=st.booleans(),
       jumps=st.sets(st.integers(0, 299), max_size=8))
def test_latencies_read_once_at_the_end_equal_those_read_after_every_collection(world, budget, small_blocks, jumps):
    """A collection of a chunk's oldest packets only notes them; their ages are computed together
    when read or before the chunk goes. Read once at the end, over many chunks (packets carried
    over, drops between buffered packets), they are the ages read after every collection."""
    late, eager = _stepped_and_plain(world, 60.0, small_blocks)[:2]
    t = 0.0
    for i in range(300):
        t += 900.0 if i in jumps else 60.0
        if t > late._horizon:
            break
        for bank in (late, eager):
            bank.sync(t)
            bank.collect(i % bank.count, budget, t)
        eager.latencies  # read: the runs noted so far are computed
    assert np.concatenate(late.latencies or [np.zeros(0)]).tolist() == np.concatenate(eager.latencies or [np.zeros(0)]).tolist()
    assert len(late.latencies) <= len(eager.latencies)  # runs computed together: fewer arrays
