"""IoT traffic and node migration: memberships drawn up front, packets streamed block by block.

Each IoT node generates packets as a non-homogeneous Poisson process whose rate is the profile of
the cluster it belongs to at that instant; it is sampled by thinning (Lewis and Shedler 1979),
membership by membership (a stretch of time in one cluster): candidates at that cluster's maximum
rate, each kept with probability rate(t) / max rate. Nodes migrate
between clusters at Poisson times (per-node rate); a migrating node moves to a uniformly chosen
other active cluster and to a new position inside that cluster's disk, so both the receiving relay
and the node's radio distance change.

Relay placement, node positions and migrations (O(nodes + migrations)) are drawn when the plan is
built; packets are drawn lazily, a block of simulated time at a time (``traffic_blocks``), when the
relays reach that time (``relays.RelayBank``), so memory does not grow with the horizon. Each block
has its own random stream, so the arrivals do not depend on how many blocks are drawn at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Callable, Iterator

import numpy as np

from simulator.energy import tx_energy_j
from simulator.scenario import (
    BurstyTraffic,
    ConstantTraffic,
    DiurnalTraffic,
    PiecewiseTraffic,
    Scenario,
)
from simulator.traffic_blocks import Chunk, PacketBlocks

RateFn = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class RelaySpec:
    """One expanded cluster (a Cluster with count > 1 becomes several)."""

    cell: tuple[int, int]
    nodes: int
    radius_m: float
    packet_bits: int
    buffer_bits: int
    active_from_s: float
    rate: RateFn
    max_rate: float


class TrafficPlan:
    """Relays, node memberships, and the packet arrivals, streamed in chunks (``chunks()``).

    Built by ``build_traffic`` (arrivals drawn lazily, block by block), or from explicit arrival
    arrays (``arrival_time`` ... given: one chunk, for hand-made traffic in tests). The
    ``arrival_*`` properties of a streamed plan draw the whole horizon at once (O(arrivals) memory,
    for analysis and tests; the model never reads them), ordered by relay, then time.
    """

    def __init__(self, *, relays: list[RelaySpec], horizon_s: float, seq_start: np.ndarray, seq_cluster: np.ndarray,
                 seq_position_m: np.ndarray, switch_time: np.ndarray, switch_start: np.ndarray, node_birth_s: np.ndarray,
                 arrival_time: np.ndarray | None = None, arrival_relay: np.ndarray | None = None,
                 arrival_node: np.ndarray | None = None, arrival_node_energy_j: np.ndarray | None = None,
                 blocks: PacketBlocks | None = None, member_energy_j: np.ndarray | None = None,
                 blocks_per_chunk: int = 1):
        self.relays = relays
        self.horizon_s = float(horizon_s)
        # Node membership: node i belongs to seq_cluster[seq_start[i] + j] after its j-th migration.
        self.seq_start, self.seq_cluster, self.seq_position_m = seq_start, seq_cluster, seq_position_m
        self.switch_time, self.switch_start = switch_time, switch_start  # flattened migration times, node-major
        self.node_birth_s = node_birth_s
        self.blocks_per_chunk = blocks_per_chunk
        self._blocks = blocks
        self._single: Chunk | None = None
        if blocks is None:
            if arrival_time is None or arrival_relay is None or arrival_node is None or arrival_node_energy_j is None:
                raise ValueError("TrafficPlan: give either the arrival arrays or the packet blocks")
            order = np.lexsort((arrival_time, arrival_relay))  # relay-major, each relay in time order
            self._fixed = (np.asarray(arrival_time, float)[order], np.asarray(arrival_relay, np.int64)[order],
                           np.asarray(arrival_node, np.int64)[order])
            # Each arrival is its own row of the energy table.
            self.energy_table = np.asarray(arrival_node_energy_j, float)[order]
            self._key_node = self._fixed[2]
        else:
            self._fixed = None
            self.energy_table = member_energy_j  # per membership: one position, one relay
            self._key_node = np.repeat(np.arange(len(node_birth_s)), np.diff(seq_start))

    def chunks(self) -> Iterator[Chunk]:
        """The arrivals in time order of chunks (``blocks_per_chunk`` blocks each; one if fixed).

        A plan of one chunk (one block: every shipped scenario but city.yaml, and the training
        worlds) keeps it after drawing it, so an env that reuses a world does not draw it again;
        longer plans draw their blocks again for every bank (the same arrivals)."""
        if self._blocks is not None and self.blocks_per_chunk < self._blocks.blocks:
            yield from self._blocks.chunks(self.blocks_per_chunk)
            return
        if self._blocks is not None:  # one chunk: kept, so that episodes reusing the plan draw it once
            if self._single is None:
                self._single = next(self._blocks.chunks(self.blocks_per_chunk))
            yield self._single
            return
        time, relay, _ = self._fixed
        seg = np.searchsorted(relay, np.arange(len(self.relays) + 1)).astype(np.int64)
        yield Chunk(start_s=0.0, end_s=math.inf, time=time, seg_start=seg, key=np.arange(len(time), dtype=np.int64))

    @property
    def blocks(self) -> int:
        """Blocks of simulated time the packets are drawn in (1 for explicit arrivals)."""
        return 1 if self._blocks is None else self._blocks.blocks

    @cached_property
    def _all(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        if self._fixed is not None:
            time, relay, node = self._fixed
            return time, relay, node, self.energy_table
        parts = list(self.chunks())
        time = np.concatenate([c.time for c in parts])
        relay = np.concatenate([c.relay for c in parts])
        key = np.concatenate([c.key for c in parts])
        order = np.argsort(relay, kind="stable")  # chunks are in time order: relay-major, then time
        return time[order], relay[order], self._key_node[key[order]], self.energy_table[key[order]]

    @property
    def arrival_time(self) -> np.ndarray:
        return self._all[0]

    @property
    def arrival_relay(self) -> np.ndarray:
        return self._all[1]

    @property
    def arrival_node(self) -> np.ndarray:
        return self._all[2]

    @property
    def arrival_node_energy_j(self) -> np.ndarray:
        return self._all[3]

    @property
    def node_count(self) -> int:
        return len(self.node_birth_s)

    def cluster_of(self, node: int, t: float) -> int:
        """The cluster (relay index) node ``node`` sends to at time ``t``."""
        lo, hi = self.switch_start[node], self.switch_start[node + 1]
        j = int(np.searchsorted(self.switch_time[lo:hi], t, side="right"))
        return int(self.seq_cluster[self.seq_start[node] + j])

    @property
    def migrations(self) -> int:
        return len(self.switch_time)


def rate_function(profile, rng: np.random.Generator, horizon_s: float) -> tuple[RateFn, float]:
    """Per-node rate in packets/s as a vectorised function of time, and its maximum."""
    if isinstance(profile, ConstantTraffic):
        r = profile.rate
        return (lambda t: np.full(np.shape(t), r)), r
    if isinstance(profile, DiurnalTraffic):
        peak_h = rng.uniform(0, 24) if profile.peak_hour == "random" else profile.peak_hour
        period, mean, amp = profile.period_s, profile.mean_rate, profile.amplitude
        peak_s = peak_h / 24 * period

        def diurnal(t: np.ndarray) -> np.ndarray:
            return mean * (1 + amp * np.cos(2 * np.pi * (np.asarray(t) - peak_s) / period))

        return diurnal, mean * (1 + amp)
    if isinstance(profile, BurstyTraffic):
        edges = _on_off_edges(profile, rng, horizon_s)
        base, burst = profile.base_rate, profile.burst_rate

        def bursty(t: np.ndarray) -> np.ndarray:
            # edges[0] starts the first "on" period when the process starts on; odd count -> on.
            on = (np.searchsorted(edges, t, side="right") % 2) == 1
            return np.where(on, burst, base)

        return bursty, max(base, burst)
    if isinstance(profile, PiecewiseTraffic):
        times = np.array([p[0] for p in profile.points])
        rates = np.array([p[1] for p in profile.points])
        period = profile.period_s

        def piecewise(t: np.ndarray) -> np.ndarray:
            t = np.asarray(t, dtype=float)
            if period is not None:
                t = np.mod(t, period)
            if profile.interpolation == "linear":
                return np.interp(t, times, rates)
            return rates[np.searchsorted(times, t, side="right") - 1]

        return piecewise, float(rates.max())
    raise TypeError(f"unknown traffic profile {profile!r}")


def _on_off_edges(p: BurstyTraffic, rng: np.random.Generator, horizon_s: float) -> np.ndarray:
    """Switch instants of an alternating off/on process; starts on with its stationary chance."""
    start_on = rng.uniform() < p.mean_on_s / (p.mean_on_s + p.mean_off_s)
    edges, t, on = [], 0.0, start_on
    if start_on:
        edges.append(0.0)
    while t < horizon_s:
        t += rng.exponential(p.mean_on_s if on else p.mean_off_s)
        edges.append(t)
        on = not on
    return np.asarray(edges)


def _place_relays(scenario: Scenario, rng: np.random.Generator) -> list[tuple[int, int]]:
    m = scenario.grid.size
    fixed = [tuple(c.relay) for c in scenario.clusters if c.relay is not None]
    taken = set(fixed) | {tuple(s) for s in scenario.safe_spots}
    free = np.array([(x, y) for x in range(m) for y in range(m) if (x, y) not in taken])
    need = sum(c.count for c in scenario.clusters if c.relay is None)
    if need > len(free):
        raise ValueError(f"clusters: {need} random relays do not fit in {len(free)} free cells")
    picks = iter(map(tuple, free[rng.choice(len(free), size=need, replace=False)].tolist()))
    return [tuple(c.relay) if c.relay is not None else next(picks) for c in scenario.clusters for _ in range(c.count)]


def _disk_points(rng: np.random.Generator, n: int, centre: np.ndarray, radius: float) -> np.ndarray:
    r = radius * np.sqrt(rng.uniform(size=n))
    a = rng.uniform(0, 2 * np.pi, size=n)
    return centre + np.column_stack([r * np.cos(a), r * np.sin(a)])


def expand_relays(scenario: Scenario, rng: np.random.Generator) -> list[RelaySpec]:
    cells = _place_relays(scenario, rng)
    specs, i = [], 0
    for c in scenario.clusters:
        for _ in range(c.count):
            fn, top = rate_function(c.traffic, rng, scenario.horizon_s)
            specs.append(
                RelaySpec(
                    cell=cells[i],
                    nodes=c.nodes,
                    radius_m=c.radius_m,
                    packet_bits=c.packet_bits,
                    buffer_bits=c.buffer_bits or scenario.relays.buffer_bits,
                    active_from_s=c.active_from_s,
                    rate=fn,
                    max_rate=top,
                )
            )
            i += 1
    return specs


def build_traffic(scenario: Scenario, seed: int | None = None, blocks_per_chunk: int = 1) -> TrafficPlan:
    """Draw relay placement, node positions and migrations; the packets follow lazily, in chunks of
    ``blocks_per_chunk`` blocks (the arrivals do not depend on it)."""
    root = np.random.SeedSequence(scenario.seed if seed is None else seed)
    place_seed, node_seed, mig_seed, pkt_seed = root.spawn(4)
    place_rng, node_rng, mig_rng = (np.random.default_rng(s) for s in (place_seed, node_seed, mig_seed))
    relays = expand_relays(scenario, place_rng)
    horizon = scenario.horizon_s
    cell_m = scenario.grid.cell_m
    centres = (np.array([r.cell for r in relays], dtype=float) + 0.5) * cell_m
    active_from = np.array([r.active_from_s for r in relays])

    home = np.repeat(np.arange(len(relays)), [r.nodes for r in relays])
    n = len(home)
    birth = active_from[home]
    start_pos = np.empty((n, 2))
    first_node = np.concatenate([[0], np.cumsum([r.nodes for r in relays])])
    for k, r in enumerate(relays):  # home is sorted: relay k's nodes are one slice
        start_pos[first_node[k]:first_node[k + 1]] = _disk_points(node_rng, r.nodes, centres[k], r.radius_m)

    # Migration: per node, Poisson switch times and a uniformly chosen other active cluster. The
    # draws are scalar (a few per migration), node by node for the nodes that migrate at all; the
    # memberships and new positions are then assembled together.
    mig_rate = scenario.migration.rate_per_node_per_h / 3600.0
    alive = np.maximum(horizon - birth, 0.0)  # a cluster may appear after the horizon: never born
    counts = mig_rng.poisson(mig_rate * alive) if mig_rate > 0 else np.zeros(n, int)
    active_list, radius = active_from.tolist(), [r.radius_m for r in relays]
    every_active = float(active_from.max())  # from then on every cluster is active
    switches = np.zeros(n, dtype=np.int64)
    new_cluster, switch_time, moved_r, moved_a = [], [], [], []  # node-major, switch by switch
    for node in np.flatnonzero(counts).tolist():
        cur, born = int(home[node]), float(birth[node])
        for t in np.sort(mig_rng.uniform(born, horizon, size=int(counts[node]))).tolist():
            if t >= every_active:  # the j-th cluster other than cur, without listing them
                j = int(mig_rng.integers(len(active_list) - 1)) if len(active_list) > 1 else None
                if j is None:
                    continue
                cur = j if j < cur else j + 1
            else:
                options = [k for k, a in enumerate(active_list) if a <= t and k != cur]
                if not options:
                    continue
                cur = options[int(mig_rng.integers(len(options)))]
            new_cluster.append(cur)
            moved_r.append(radius[cur] * np.sqrt(mig_rng.uniform()))
            moved_a.append(mig_rng.uniform(0, 2 * np.pi))
            switch_time.append(t)
            switches[node] += 1
    seq_start_a = np.concatenate([[0], np.cumsum(1 + switches)]).astype(np.int64)
    switch_start_a = np.concatenate([[0], np.cumsum(switches)]).astype(np.int64)
    switch_time_a = np.asarray(switch_time, dtype=float)
    first = np.zeros(seq_start_a[-1], dtype=bool)
    first[seq_start_a[:-1]] = True  # each node's first membership: its start position
    later = np.flatnonzero(~first)  # the memberships a migration starts, node-major
    seq_cluster_a = np.repeat(home, 1 + switches).astype(np.int64)
    seq_cluster_a[later] = np.asarray(new_cluster, dtype=np.int64)
    t0 = np.repeat(birth, 1 + switches).astype(float)
    t0[later] = switch_time_a
    t1 = np.full(len(t0), float(horizon))
    t1[later - 1] = switch_time_a  # a membership ends where the node's next one starts
    t1 = np.maximum(t1, t0)  # never born (after the horizon): an empty span
    seq_pos = np.empty((len(seq_cluster_a), 2))
    seq_pos[first] = start_pos
    if moved_r:
        r_, a_ = np.asarray(moved_r), np.asarray(moved_a)
        seq_pos[later] = centres[seq_cluster_a[later]] + np.column_stack([r_ * np.cos(a_), r_ * np.sin(a_)])

    # Packets: drawn lazily, block by block (simulator/traffic_blocks.py), each membership at its
    # cluster's largest rate over its time span, thinned to rate(t) / max rate.
    blocks = PacketBlocks([r.rate for r in relays], np.array([r.max_rate for r in relays]), seq_cluster_a, t0, t1,
                          horizon, pkt_seed)

    # A node's radio energy per packet is fixed within a membership (one position, one relay).
    bits = np.array([r.packet_bits for r in relays], dtype=float)[seq_cluster_a]
    d2 = ((seq_pos - centres[seq_cluster_a]) ** 2).sum(axis=1)
    return TrafficPlan(
        relays=relays,
        horizon_s=float(horizon),
        seq_start=seq_start_a,
        seq_cluster=seq_cluster_a,
        seq_position_m=seq_pos,
        switch_time=switch_time_a,
        switch_start=switch_start_a,
        node_birth_s=birth,
        blocks=blocks,
        member_energy_j=tx_energy_j(scenario.radio, bits, d2),
        blocks_per_chunk=blocks_per_chunk,
    )
