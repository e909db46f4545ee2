"""Relay buffers, taking in pre-generated arrivals lazily and exactly.

Between two looks at the relays nothing leaves a buffer (collection only happens at slot
instants, right after a sync), so bringing every relay up to time ``t`` at once gives the same
buffers, drops and latencies as an event per packet: the packets that arrived since the last sync
are taken in time order until the buffer is full (tail drop, whole packets), the rest are dropped
and counted. All quantities are integers of bits, so generated = collected + dropped + buffered
holds exactly.

Profiling showed a sync costs ~4x less as a plain loop over the few packets of one slot, on
Python lists, than as a dozen NumPy calls on tiny arrays, so the per-relay counters are lists;
read-only NumPy views (``buffered_bits`` ...) are offered for analysis.
"""

from __future__ import annotations

from bisect import bisect_right

import numpy as np

from simulator.traffic import TrafficPlan

BULK_SYNC = 256  # arrivals in one sync above which relays are brought up to date relay by relay


class RelayBank:
    def __init__(self, plan: TrafficPlan):
        k = len(plan.relays)
        self.count = k
        # Relay-major arrival times (each relay's packets contiguous, in time order), for latency.
        counts = np.bincount(plan.arrival_relay, minlength=k)
        self.seg_start = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        self._seg_end = (self.seg_start + counts).tolist()
        self.times = plan.arrival_time
        self.node_energy = plan.arrival_node_energy_j
        self.dropped = np.zeros(len(self.times), dtype=bool)
        # The same arrivals merged in time order (stable: a relay's own order is kept).
        order = np.argsort(self.times, kind="stable")
        self._arrival_time = self.times[order].tolist()
        self._arrival_relay = plan.arrival_relay[order].tolist()
        self._cursor = 0
        self._horizon = plan.horizon_s
        self.packet_bits = np.array([r.packet_bits for r in plan.relays], dtype=np.int64)
        self.capacity_bits = np.array([r.buffer_bits for r in plan.relays], dtype=np.int64)
        self._pkt = self.packet_bits.tolist()
        self._cap = self.capacity_bits.tolist()
        self.buffered = [0] * k  # bits
        self.collected = [0] * k
        self.dropped_count = [0] * k  # packets
        self.dropped_total_bits = 0
        self.room = [c // p for c, p in zip(self._cap, self._pkt)]  # whole packets that still fit
        self.next_idx = self.seg_start.tolist()  # first arrival of each relay not yet taken in
        self.head_idx = self.seg_start.tolist()  # oldest packet possibly still buffered
        self.head_taken = [0] * k  # bits already collected of the head packet
        self._maybe_dropped = [False] * k  # a dropped packet may lie between head and next arrival
        self.now = -1.0  # not synced yet
        self.latencies: list[np.ndarray] = []  # per collection: ages of the packets completed

    # NumPy views for analysis and metrics (copies: the lists are the state).
    @property
    def buffered_bits(self) -> np.ndarray:
        return np.array(self.buffered, dtype=np.int64)

    @property
    def collected_bits(self) -> np.ndarray:
        return np.array(self.collected, dtype=np.int64)

    @property
    def buffered_total_bits(self) -> int:
        return sum(self.buffered)

    @property
    def dropped_bits(self) -> np.ndarray:
        return np.array(self.dropped_count, dtype=np.int64) * self.packet_bits

    def sync(self, t: float) -> None:
        """Take in every arrival with time <= t."""
        if t == self.now:
            return
        if t > self._horizon + 1e-6:
            raise ValueError(f"relays: cannot advance to {t} s, traffic was generated up to {self._horizon} s")
        self.now = t
        start = self._cursor
        end = bisect_right(self._arrival_time, t, start)
        if end == start:
            return
        if end - start > BULK_SYNC:
            self._sync_bulk(t, end)
            return
        relay_of, room, buffered, nxt, pkt = self._arrival_relay, self.room, self.buffered, self.next_idx, self._pkt
        for a in range(start, end):
            r = relay_of[a]
            if room[r]:
                room[r] -= 1
                buffered[r] += pkt[r]
            else:
                self.dropped[nxt[r]] = True
                self.dropped_count[r] += 1
                self.dropped_total_bits += pkt[r]
                self._maybe_dropped[r] = True
            nxt[r] += 1
        self._cursor = end

    def _sync_bulk(self, t: float, end: int) -> None:
        """``sync`` for a long gap (a window that starts late in the day): relay by relay at once.

        Nothing leaves a buffer during a sync and a relay's packets are all the same size, so of a
        relay's n new packets the first ``room`` are taken in and the rest dropped, exactly as the
        packet loop would.
        """
        room, nxt, pkt = self.room, self.next_idx, self._pkt
        for r in range(self.count):
            lo = nxt[r]
            n = int(np.searchsorted(self.times[lo:self._seg_end[r]], t, side="right"))
            if n == 0:
                continue
            taken = min(room[r], n)
            room[r] -= taken
            self.buffered[r] += taken * pkt[r]
            if n > taken:
                self.dropped[lo + taken:lo + n] = True
                self.dropped_count[r] += n - taken
                self.dropped_total_bits += (n - taken) * pkt[r]
                self._maybe_dropped[r] = True
            nxt[r] = lo + n
        self._cursor = end

    def collect(self, k: int, budget_bits: int, t: float) -> int:
        """Move up to ``budget_bits`` from relay k's buffer (FIFO); returns the bits collected."""
        take = min(budget_bits, self.buffered[k])
        if take <= 0:
            return 0
        pkt = self._pkt[k]
        lo, hi = self.head_idx[k], self.next_idx[k]
        done_bits = self.head_taken[k] + take
        completed = done_bits // pkt
        if self._maybe_dropped[k]:
            held = lo + np.flatnonzero(~self.dropped[lo:hi])  # buffered packets, oldest first
            if completed:
                self.latencies.append(t - self.times[held[:completed]])
            self.head_idx[k] = int(held[completed]) if completed < len(held) else hi
        else:
            if completed:
                self.latencies.append(t - self.times[lo : lo + completed])
            self.head_idx[k] = lo + completed
        self.head_taken[k] = done_bits % pkt
        self.buffered[k] -= take
        self.collected[k] += take
        if self.buffered[k] == 0:
            self._maybe_dropped[k] = False
        self.room[k] = (self._cap[k] - self.buffered[k]) // pkt
        return take

    def received_packets(self) -> np.ndarray:
        return np.array(self.next_idx, dtype=np.int64) - self.seg_start

    def generated_bits(self) -> np.ndarray:
        return self.received_packets() * self.packet_bits

    def received_node_energy_j(self) -> float:
        """Radio energy the IoT nodes spent on every packet generated so far."""
        return float(sum(self.node_energy[s:e].sum() for s, e in zip(self.seg_start.tolist(), self.next_idx)))
