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
        # Each relay's arrivals are followed by one sentinel (time +inf, never taken in), so
        # "the next arrival of every relay" is a plain gather with no bounds checks.
        counts = np.bincount(plan.arrival_relay, minlength=k)
        self.seg_start = np.concatenate([[0], np.cumsum(counts + 1)[:-1]]).astype(np.int64)
        self.seg_end = self.seg_start + counts  # index of the sentinel
        n = len(plan.arrival_time) + k
        real = np.ones(n, dtype=bool)
        real[self.seg_end] = False
        self.times = np.full(n, np.inf)
        self.times[real] = plan.arrival_time
        self.node_energy = np.zeros(n)
        self.node_energy[real] = plan.arrival_node_energy_j
        # One sorted key per arrival (relay band + time) so a single searchsorted syncs all relays.
        top = float(plan.arrival_time.max()) if len(plan.arrival_time) else 0.0
        stride = max(top, plan.horizon_s) + 2.0
        relay_of = np.repeat(np.arange(k), counts + 1)
        self._keys = np.where(real, self.times, stride - 0.5) + stride * relay_of
        self._offsets = stride * np.arange(k)
        self._horizon = stride - 2.0
        self.packet_bits = np.array([r.packet_bits for r in plan.relays], dtype=np.int64)
        self.capacity_bits = np.array([r.buffer_bits for r in plan.relays], dtype=np.int64)
        self.next_idx = self.seg_start.copy()  # first arrival not yet taken in
        self.head_idx = self.seg_start.copy()  # oldest packet possibly still buffered
        self.head_taken = np.zeros(k, dtype=np.int64)  # bits already collected of the head packet
        self.buffered_bits = np.zeros(k, dtype=np.int64)
        self.dropped_bits = np.zeros(k, dtype=np.int64)
        self.collected_bits = np.zeros(k, dtype=np.int64)
        self.dropped = np.zeros(n, dtype=bool)
        self._room = self.capacity_bits // self.packet_bits  # whole packets that still fit
        self._maybe_dropped = [False] * k  # a dropped packet may lie between head and next arrival
        self.now = -1.0  # not synced yet
        self.latencies: list[np.ndarray] = []  # per collection: ages of the packets completed

    def sync(self, t: float) -> None:
        """Take in every arrival with time <= t."""
        if t == self.now:
            return
        self.now = t
        if t > self._horizon:
            raise ValueError(f"relays: cannot advance to {t} s, traffic was generated up to {self._horizon} s")
        new_idx = self._keys.searchsorted(self._offsets + t, side="right")
        n_new = new_idx - self.next_idx
        if np.count_nonzero(self._room < n_new):
            accepted = np.minimum(n_new, self._room)
            overflow = n_new - accepted
            self.dropped_bits += overflow * self.packet_bits
            for k in np.flatnonzero(overflow):
                self.dropped[self.next_idx[k] + accepted[k] : new_idx[k]] = True
                self._maybe_dropped[k] = True
        else:
            accepted = n_new
        self._room -= accepted
        self.buffered_bits += accepted * self.packet_bits
        self.next_idx = new_idx

    def collect(self, k: int, budget_bits: int, t: float) -> int:
        """Move up to ``budget_bits`` from relay k's buffer (FIFO); returns the bits collected."""
        take = int(min(budget_bits, self.buffered_bits[k]))
        if take <= 0:
            return 0
        pkt = int(self.packet_bits[k])
        lo, hi = int(self.head_idx[k]), int(self.next_idx[k])
        done_bits = int(self.head_taken[k]) + take
        completed = done_bits // pkt
        if self._maybe_dropped[k]:
            held = lo + np.flatnonzero(~self.dropped[lo:hi])  # buffered packets, oldest first
            if completed:
                self.latencies.append(t - self.times[held[:completed]])
            self.head_idx[k] = held[completed] if completed < len(held) else hi
        else:
            if completed:
                self.latencies.append(t - self.times[lo : lo + completed])
            self.head_idx[k] = lo + completed
        self.head_taken[k] = done_bits % pkt
        self.buffered_bits[k] -= take
        self.collected_bits[k] += take
        if self.buffered_bits[k] == 0:
            self._maybe_dropped[k] = False
        self._room[k] = (self.capacity_bits[k] - self.buffered_bits[k]) // pkt
        return take

    def generated_bits(self) -> np.ndarray:
        return (self.next_idx - self.seg_start) * self.packet_bits

    def received_node_energy_j(self) -> float:
        """Radio energy the IoT nodes spent on every packet generated so far."""
        return float(sum(self.node_energy[s:e].sum() for s, e in zip(self.seg_start, self.next_idx)))

    def received_packets(self) -> np.ndarray:
        return self.next_idx - self.seg_start
