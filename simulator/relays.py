"""Relay buffers, taking in pre-generated arrivals lazily and exactly.

Between two looks at the relays nothing leaves a buffer (collection only happens at slot
instants, right after a sync), so bringing every relay up to time ``t`` in one vectorised step
gives the same buffers, drops and latencies as processing packet by packet: the packets that
arrived since the last sync are taken in order until the buffer is full (tail drop, whole
packets), the rest are dropped and counted. All quantities are integers of bits, so
generated = collected + dropped + buffered holds exactly.
"""

from __future__ import annotations

import numpy as np

from simulator.traffic import TrafficPlan


class RelayBank:
    def __init__(self, plan: TrafficPlan):
        k = len(plan.relays)
        self.count = k
        self.times = plan.arrival_time
        self.node_energy = plan.arrival_node_energy_j
        bounds = np.searchsorted(plan.arrival_relay, np.arange(k + 1))
        self.seg_start = bounds[:-1].astype(np.int64)
        self.seg_end = bounds[1:].astype(np.int64)
        # One sorted key per arrival so a single searchsorted syncs all relays.
        self._stride = float(self.times.max() + 1.0) if len(self.times) else 1.0
        self._keys = self.times + self._stride * plan.arrival_relay
        self._offsets = self._stride * np.arange(k)
        self.packet_bits = np.array([r.packet_bits for r in plan.relays], dtype=np.int64)
        self.capacity_bits = np.array([r.buffer_bits for r in plan.relays], dtype=np.int64)
        self.next_idx = self.seg_start.copy()  # first arrival not yet taken in
        self.head_idx = self.seg_start.copy()  # oldest packet possibly still buffered
        self.head_taken = np.zeros(k, dtype=np.int64)  # bits already collected of the head packet
        self.buffered_bits = np.zeros(k, dtype=np.int64)
        self.dropped_bits = np.zeros(k, dtype=np.int64)
        self.collected_bits = np.zeros(k, dtype=np.int64)
        self.dropped = np.zeros(len(self.times), dtype=bool)
        self.now = 0.0
        self._next_arrival = self._first_pending()
        self.latencies: list[np.ndarray] = []  # per collection: ages of the packets completed

    def _first_pending(self) -> float:
        pending = self.next_idx < self.seg_end
        if not pending.any():
            return np.inf
        return float(self.times[self.next_idx[pending]].min())

    def sync(self, t: float) -> None:
        """Take in every arrival with time <= t."""
        self.now = t
        if t < self._next_arrival:
            return
        new_idx = np.searchsorted(self._keys, self._offsets + t, side="right")
        n_new = new_idx - self.next_idx
        room = (self.capacity_bits - self.buffered_bits) // self.packet_bits
        accepted = np.minimum(n_new, room)
        self.buffered_bits += accepted * self.packet_bits
        overflow = n_new - accepted
        if overflow.any():
            self.dropped_bits += overflow * self.packet_bits
            for k in np.flatnonzero(overflow):
                self.dropped[self.next_idx[k] + accepted[k] : new_idx[k]] = True
        self.next_idx = new_idx
        self._next_arrival = self._first_pending()

    def collect(self, k: int, budget_bits: int, t: float) -> int:
        """Move up to ``budget_bits`` from relay k's buffer (FIFO); returns the bits collected."""
        take = int(min(budget_bits, self.buffered_bits[k]))
        if take <= 0:
            return 0
        pkt = int(self.packet_bits[k])
        lo, hi = int(self.head_idx[k]), int(self.next_idx[k])
        held = lo + np.flatnonzero(~self.dropped[lo:hi])  # buffered packets, oldest first
        done_bits = int(self.head_taken[k]) + take
        completed = done_bits // pkt
        if completed:
            self.latencies.append(t - self.times[held[:completed]])
        self.head_taken[k] = done_bits % pkt
        self.head_idx[k] = held[completed] if completed < len(held) else hi
        self.buffered_bits[k] -= take
        self.collected_bits[k] += take
        return take

    def generated_bits(self) -> np.ndarray:
        return (self.next_idx - self.seg_start) * self.packet_bits

    def received_node_energy_j(self) -> float:
        """Radio energy the IoT nodes spent on every packet generated so far."""
        return float(sum(self.node_energy[s:e].sum() for s, e in zip(self.seg_start, self.next_idx)))

    def received_packets(self) -> np.ndarray:
        return self.next_idx - self.seg_start
