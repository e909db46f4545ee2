"""IoT traffic and node migration, generated for a whole episode at once (vectorised).

Each IoT node generates packets as a non-homogeneous Poisson process whose rate is the profile of
the cluster it belongs to at that instant; it is sampled by thinning (Lewis and Shedler 1979),
membership by membership (a stretch of time in one cluster): candidates at that cluster's maximum
rate, each kept with probability rate(t) / max rate. Nodes migrate
between clusters at Poisson times (per-node rate); a migrating node moves to a uniformly chosen
other active cluster and to a new position inside that cluster's disk, so both the receiving relay
and the node's radio distance change.

Generating everything up front keeps per-packet events out of the SimPy hot path: relays take in
their arrivals lazily, when the model looks at them (see ``relays.RelayBank``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from simulator.energy import tx_energy_j
from simulator.scenario import (
    BurstyTraffic,
    ConstantTraffic,
    DiurnalTraffic,
    PiecewiseTraffic,
    Scenario,
)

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


@dataclass(frozen=True)
class TrafficPlan:
    relays: list[RelaySpec]
    horizon_s: float
    # Arrivals, sorted by (relay, time).
    arrival_time: np.ndarray  # float64 seconds
    arrival_relay: np.ndarray  # int64 relay index
    arrival_node: np.ndarray  # int64 node index
    arrival_node_energy_j: np.ndarray  # first-order radio energy of the node's transmission
    # Node membership: node i belongs to seq_cluster[seq_start[i] + j] after its j-th migration.
    seq_start: np.ndarray
    seq_cluster: np.ndarray
    seq_position_m: np.ndarray  # (n, 2) node position in metres for each membership
    switch_time: np.ndarray  # flattened migration times, node-major
    switch_start: np.ndarray
    node_birth_s: np.ndarray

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


def build_traffic(scenario: Scenario, seed: int | None = None) -> TrafficPlan:
    """Draw relay placement, node positions, migrations and every packet arrival of an episode."""
    root = np.random.SeedSequence(scenario.seed if seed is None else seed)
    place_rng, node_rng, mig_rng, pkt_rng = (np.random.default_rng(s) for s in root.spawn(4))
    relays = expand_relays(scenario, place_rng)
    horizon = scenario.horizon_s
    cell_m = scenario.grid.cell_m
    centres = (np.array([r.cell for r in relays], dtype=float) + 0.5) * cell_m
    active_from = np.array([r.active_from_s for r in relays])

    home = np.repeat(np.arange(len(relays)), [r.nodes for r in relays])
    n = len(home)
    birth = active_from[home]
    start_pos = np.empty((n, 2))
    for k, r in enumerate(relays):
        sel = home == k
        start_pos[sel] = _disk_points(node_rng, int(sel.sum()), centres[k], r.radius_m)

    # Migration: per node, Poisson switch times and a uniformly chosen other active cluster. The
    # draws are scalar (a few per migration); the new positions are computed together afterwards.
    mig_rate = scenario.migration.rate_per_node_per_h / 3600.0
    seq_cluster, seq_start, switch_time, switch_start = [], [0], [], [0]
    seg_t0, seg_t1 = [], []  # each membership's time span
    moved_r, moved_a = [], []  # polar draws of each migration's new position, in membership order
    alive = np.maximum(horizon - birth, 0.0)  # a cluster may appear after the horizon: never born
    counts = mig_rng.poisson(mig_rate * alive) if mig_rate > 0 else np.zeros(n, int)
    active_list, radius = active_from.tolist(), [r.radius_m for r in relays]
    for cur, c, born in zip(home.tolist(), counts.tolist(), birth.tolist()):
        seq_cluster.append(cur)
        seg_t0.append(born)
        for t in np.sort(mig_rng.uniform(born, horizon, size=c)).tolist() if c else ():
            options = [k for k, a in enumerate(active_list) if a <= t and k != cur]
            if not options:
                continue
            cur = options[int(mig_rng.integers(len(options)))]
            seq_cluster.append(cur)
            moved_r.append(radius[cur] * np.sqrt(mig_rng.uniform()))
            moved_a.append(mig_rng.uniform(0, 2 * np.pi))
            switch_time.append(t)
            seg_t1.append(t)
            seg_t0.append(t)
        seg_t1.append(horizon)
        seq_start.append(len(seq_cluster))
        switch_start.append(len(switch_time))
    first = np.zeros(len(seq_cluster), dtype=bool)
    first[seq_start[:-1]] = True  # each node's first membership: its start position
    seq_pos = np.empty((len(seq_cluster), 2))
    seq_pos[first] = start_pos
    if moved_r:
        r_, a_ = np.asarray(moved_r), np.asarray(moved_a)
        seq_pos[~first] = centres[np.asarray(seq_cluster)[~first]] + np.column_stack([r_ * np.cos(a_), r_ * np.sin(a_)])
    seq_cluster_a = np.asarray(seq_cluster, dtype=np.int64)
    seq_start_a = np.asarray(seq_start, dtype=np.int64)
    switch_time_a = np.asarray(switch_time, dtype=float)
    switch_start_a = np.asarray(switch_start, dtype=np.int64)

    # Packets: thinning (Lewis and Shedler 1979) per membership, i.e. per stretch of time a node
    # spends in one cluster: candidates at that cluster's largest rate, each kept with probability
    # rate(t) / max rate.
    seg = np.arange(len(seq_cluster_a))
    seg_node = np.repeat(np.arange(n), np.diff(seq_start_a))
    t0 = np.asarray(seg_t0, dtype=float)
    span = np.maximum(np.asarray(seg_t1, dtype=float) - t0, 0.0)  # never born: an empty span
    seg_max = np.array([r.max_rate for r in relays])[seq_cluster_a]
    cand = pkt_rng.poisson(seg_max * span)
    c_member = np.repeat(seg, cand)
    c_time = t0[c_member] + pkt_rng.uniform(size=len(c_member)) * span[c_member]
    u = pkt_rng.uniform(size=len(c_member)) * seg_max[c_member]
    c_relay = seq_cluster_a[c_member]
    # Kept arrivals, relay by relay, each relay's in time order. Candidates are grouped by relay in
    # one stable sort (each group in index order, as a scan per relay would give it), so the cost
    # does not grow with K at a fixed number of candidates.
    by_relay = np.argsort(c_relay, kind="stable")
    bounds = np.searchsorted(c_relay[by_relay], np.arange(len(relays) + 1))
    parts = []
    for k, r in enumerate(relays):
        sel = by_relay[bounds[k]:bounds[k + 1]]
        sel = sel[u[sel] < r.rate(c_time[sel])]
        parts.append(sel[np.argsort(c_time[sel], kind="stable")])
    kept = np.concatenate(parts)
    a_time, a_relay, a_member = c_time[kept], c_relay[kept], c_member[kept]

    # A node's radio energy per packet is fixed within a membership (one position, one relay).
    bits = np.array([r.packet_bits for r in relays], dtype=float)[seq_cluster_a]
    d2 = ((seq_pos - centres[seq_cluster_a]) ** 2).sum(axis=1)
    energy = tx_energy_j(scenario.radio, bits, d2)[a_member]

    return TrafficPlan(
        relays=relays,
        horizon_s=float(horizon),
        arrival_time=a_time,
        arrival_relay=a_relay.astype(np.int64),
        arrival_node=seg_node[a_member].astype(np.int64),
        arrival_node_energy_j=energy,
        seq_start=seq_start_a,
        seq_cluster=seq_cluster_a,
        seq_position_m=seq_pos,
        switch_time=switch_time_a,
        switch_start=switch_start_a,
        node_birth_s=birth,
    )
