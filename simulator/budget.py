"""The work budget: how much a scenario would make the simulator do, estimated before it runs.

Field bounds (``simulator.scenario_limits``) keep each number sane; this module bounds what they
imply together. Each quantity below is an expected value or an upper bound computed from the
fields alone (no random draws) in well under a millisecond, and a scenario over any limit is refused with a
``BudgetError`` that names the field and the estimate. docs/model.md ("Limits") gives the reasons.

- ``packets``: packet candidates the traffic draws (thinning at each cluster's peak rate):
  ``nodes x peak rate x time active`` summed over clusters. They are drawn in blocks of simulated
  time (``simulator/traffic_blocks.py``), so they cost time (~0.15 us each), not memory.
  The expected number of packets kept (``nodes x mean rate x time``) is reported beside it.
- ``nodes``: IoT nodes in total (a Python step and ~250 bytes of arrays per node, held all episode).
- ``held``: packets whose arrival time is kept at once: the buffered ones (per relay at most its
  buffer's worth, and at most its expected packets) plus those delivered (their latencies: at most
  a link budget's worth per slot, and at most the packets generated). 8 bytes each.
- ``switches``: bursty on/off switches (drawn one at a time): ``2 horizon / (on + off)`` per relay.
- ``migration``: expected migrations (each drawn and recorded one by one), and migrations x relays
  (each picks among the active clusters).
- ``slots``: decisions, at most ``horizon_s / slot_s`` (one planner call and trace row each).
- ``trace``: slots x relays, the per-slot snapshot of every relay's buffer the trace keeps
  (limit: 20 x ``max_slots`` unless set).
- ``range``: relays x cells of the collection disk, the range table built before the first slot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from simulator.scenario_model import (
    BurstyTraffic,
    ConstantTraffic,
    DiurnalTraffic,
    PiecewiseTraffic,
    Scenario,
    ScenarioError,
)


@dataclass(frozen=True)
class Limits:
    """Budget per scenario; raise one deliberately (``collector-sim run --max-packets``)."""

    max_packets: float = 4e8  # about a minute of drawing (~0.15 us a draw); city.yaml draws 1.6e8
    max_nodes: int = 1_500_000  # ~250 bytes of per-node state and a Python step each; city.yaml has 1,000,000
    max_held_packets: float = 5e7  # arrival times of buffered and delivered packets, 8 bytes each: 400 MB
    max_switches: float = 2e6
    max_migration_work: float = 2e7
    max_migrations: float = 2e6  # a Python step and four list entries each: 1e7 took 77 s and 2.8 GB
    max_slots: float = 5e5  # ~1 min and ~400 MB of trace at 20 relays; the shipped files have <= 8,640
    max_trace_cells: float | None = None  # None: 20 relays' worth of max_slots

    @property
    def trace_cells(self) -> float:
        return 20 * self.max_slots if self.max_trace_cells is None else self.max_trace_cells
    max_range_cells: float = 5e5  # relays x cells in range: the model's table and the planners' layout (~240 B each)


DEFAULT_LIMITS = Limits()


@dataclass(frozen=True)
class Work:
    nodes: int
    packets: float  # expected packets kept
    draws: float  # packet candidates drawn (the memory that counts)
    switches: float
    migrations: float
    slots: float
    relays: int
    range_cells: float
    held: float = 0.0  # packets whose arrival time may be kept at once (buffered + delivered)

    @property
    def migration_work(self) -> float:
        return self.migrations * self.relays

    @property
    def trace_cells(self) -> float:
        return self.slots * self.relays


class BudgetError(ScenarioError):
    """A valid scenario whose work would exceed the budget."""

    def __init__(self, message: str, work: Work):
        super().__init__(message)
        self.work = work


def mean_and_peak_rate(profile) -> tuple[float, float]:
    """Per-node packet rate: its long-run mean and its maximum (packets/s)."""
    if isinstance(profile, ConstantTraffic):
        return profile.rate, profile.rate
    if isinstance(profile, DiurnalTraffic):
        return profile.mean_rate, profile.mean_rate * (1 + profile.amplitude)
    if isinstance(profile, BurstyTraffic):
        on, off = profile.mean_on_s, profile.mean_off_s
        mean = (profile.burst_rate * on + profile.base_rate * off) / (on + off)
        return mean, max(profile.base_rate, profile.burst_rate)
    if isinstance(profile, PiecewiseTraffic):
        times = np.array([p[0] for p in profile.points])
        rates = np.array([p[1] for p in profile.points])
        end = profile.period_s if profile.period_s is not None else times[-1]
        if end <= times[-1] or len(times) == 1:  # the table's tail holds: weight the last rate
            end = times[-1] + max(end, 1.0)
        edges = np.append(times, end)
        if profile.interpolation == "linear":
            seg = (rates + np.append(rates[1:], rates[-1])) / 2
        else:
            seg = rates
        return float((seg * np.diff(edges)).sum() / (edges[-1] - edges[0])), float(rates.max())
    raise TypeError(f"unknown traffic profile {profile!r}")


def _disk_cells(radius: float) -> int:
    r = int(math.floor(radius + 1e-9))
    return (2 * r + 1) ** 2


def estimate(s: Scenario) -> Work:
    """The work ``s`` implies, from its fields alone."""
    h = s.horizon_s
    k = s.relay_count
    rates = [mean_and_peak_rate(c.traffic) for c in s.clusters]
    node_time = [c.count * c.nodes * max(h - c.active_from_s, 0.0) for c in s.clusters]
    top = max(p for _, p in rates)
    mig = s.migration.rate_per_node_per_h / 3600.0
    # Nodes that migrate may draw at any cluster's peak rate: bound them by the largest.
    draws = sum(t * (top if mig > 0 else p) for t, (_, p) in zip(node_time, rates))
    switches = sum(
        c.count * (2 * h / (c.traffic.mean_on_s + c.traffic.mean_off_s) + 2)
        for c in s.clusters
        if isinstance(c.traffic, BurstyTraffic)
    )
    slots = math.floor(h / s.slot_s)
    packets = sum(t * m for t, (m, _) in zip(node_time, rates))
    buffered = sum(
        c.count * min((c.buffer_bits or s.relays.buffer_bits) // c.packet_bits, t * m / max(c.count, 1))
        for c, t, (m, _) in zip(s.clusters, node_time, rates)
    )
    smallest = min(c.packet_bits for c in s.clusters)
    delivered = min(packets, slots * (s.link.rate_bps * s.slot_s / smallest + 1))
    return Work(
        held=buffered + delivered,
        nodes=sum(c.count * c.nodes for c in s.clusters),
        packets=packets,
        draws=draws,
        switches=switches,
        migrations=mig * sum(node_time),
        slots=slots,
        relays=k,
        range_cells=k * _disk_cells(s.link.range_cells),
    )


def _g(x: float) -> str:
    return f"{x:,.0f}" if x < 1e6 else f"{x:.3g}"


def _biggest(values: list[float]) -> int:
    return max(range(len(values)), key=lambda i: (values[i], -i))


def problems(s: Scenario, limits: Limits = DEFAULT_LIMITS) -> tuple[Work, list[str]]:
    """The estimate and one line per limit it exceeds (``field: what, estimate, limit``)."""
    w = estimate(s)
    out: list[str] = []
    h = s.horizon_s
    if w.nodes > limits.max_nodes:
        i = _biggest([c.count * c.nodes for c in s.clusters])
        out.append(f"clusters[{i}].nodes: {_g(w.nodes)} IoT nodes in total (nodes x count), over the budget of {_g(limits.max_nodes)}")
    if w.switches > limits.max_switches:
        per = [c.count * h / (c.traffic.mean_on_s + c.traffic.mean_off_s) if isinstance(c.traffic, BurstyTraffic) else 0.0 for c in s.clusters]
        i = _biggest(per)
        out.append(
            f"clusters[{i}].traffic.mean_on_s: bursty on/off periods this short switch about {_g(w.switches)} times "
            f"over horizon_s {h:g} s, over the budget of {_g(limits.max_switches)} switches"
        )
    if w.draws > limits.max_packets:
        per = [c.count * c.nodes * max(h - c.active_from_s, 0.0) * mean_and_peak_rate(c.traffic)[1] for c in s.clusters]
        i = _biggest(per)
        out.append(
            f"clusters[{i}].traffic: the traffic would draw about {_g(w.draws)} packets (nodes x peak rate x time "
            f"active; about {_g(w.packets)} kept at the mean rate), over the budget of {_g(limits.max_packets)} "
            f"packets (about 0.15 us of drawing each; run, validate and replay take --max-packets to raise it)"
        )
    if w.held > limits.max_held_packets:
        per = [c.count * ((c.buffer_bits or s.relays.buffer_bits) // c.packet_bits) for c in s.clusters]
        i = _biggest(per)
        out.append(
            f"clusters[{i}].buffer_bits: up to {_g(w.held)} packets buffered or delivered (buffers of packets, "
            f"and link.rate_bps x slot per slot), whose arrival times are kept, over the budget of "
            f"{_g(limits.max_held_packets)} (8 bytes each)"
        )
    if w.migrations > limits.max_migrations:
        out.append(
            f"migration.rate_per_node_per_h: about {_g(w.migrations)} migrations (nodes x rate x time), over the "
            f"budget of {_g(limits.max_migrations)} (each is drawn and recorded one by one)"
        )
    elif w.migration_work > limits.max_migration_work:
        out.append(
            f"migration.rate_per_node_per_h: about {_g(w.migrations)} migrations x {w.relays} relays to choose from "
            f"= {_g(w.migration_work)}, over the budget of {_g(limits.max_migration_work)}"
        )
    if w.range_cells > limits.max_range_cells:
        out.append(
            f"link.range_cells: {w.relays} relays x {_g(_disk_cells(s.link.range_cells))} cells in range "
            f"= {_g(w.range_cells)} table cells, over the budget of {_g(limits.max_range_cells)}"
        )
    slot = s.slot_s
    if w.slots > limits.max_slots:
        out.append(
            f"horizon_s: {h:g} s of slots of {slot:.3g} s (grid.cell_m / mobile.platform.speed_mps) is up to "
            f"{_g(w.slots)} slots, over the budget of {_g(limits.max_slots)} (run, validate and replay take --max-slots to raise it)"
        )
    elif w.trace_cells > limits.trace_cells:
        out.append(
            f"horizon_s: up to {_g(w.slots)} slots x {w.relays} relays = {_g(w.trace_cells)} trace cells, "
            f"over the budget of {_g(limits.trace_cells)} (20 x --max-slots, an option of run, validate and replay)"
        )
    return w, out


def check_budget(s: Scenario, limits: Limits = DEFAULT_LIMITS, source: str = "<scenario>") -> Work:
    """The estimate of ``s``; raises BudgetError naming each field over ``limits``."""
    w, lines = problems(s, limits)
    if lines:
        raise BudgetError(
            f"{source}: over the work budget (docs/model.md, Limits), {len(lines)} problem(s):\n"
            + "\n".join(f"  {line}" for line in lines),
            w,
        )
    return w


def limits_with(**changes: float | None) -> Limits:
    """DEFAULT_LIMITS with the given fields replaced (None leaves a field as it is)."""
    known = {f.name for f in fields(Limits)}
    bad = set(changes) - known
    if bad:
        raise TypeError(f"unknown limits {sorted(bad)}")
    return Limits(**{**DEFAULT_LIMITS.__dict__, **{k: v for k, v in changes.items() if v is not None}})
