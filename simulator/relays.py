"""Relay buffers, taking in the streamed arrivals lazily and exactly.

Between two looks at the relays nothing leaves a buffer (collection only happens at slot
instants, right after a sync), so bringing every relay up to time ``t`` at once gives the same
buffers, drops and latencies as an event per packet: the packets that arrived since the last sync
are taken in time order until the buffer is full (tail drop, whole packets), the rest are dropped
and counted. All quantities are integers of bits, so generated = collected + dropped + buffered
holds exactly.

The arrivals come in chunks of simulated time (``TrafficPlan.chunks``). Only the current chunk is
held; when the relays pass its end, the arrival times of the packets still buffered are moved to a
per-relay carry (at most a buffer's worth of packets each) and the chunk is let go, so memory is
O(chunk + buffered packets + memberships), not O(horizon). The node radio energy is counted per
membership (integers), so it does not depend on where the chunks end either.

Profiling showed a sync costs ~4x less as plain Python over the few packets of one slot, on
lists, than as a dozen NumPy calls on tiny arrays, so the per-relay counters are lists; read-only
NumPy views (``buffered_bits`` ...) are offered for analysis. A light sync counts the new packets
per relay in one C-level pass (a dict from the slot's arrivals, in time order, to the index after
each relay's last one) and then updates only the relays that got packets, with the same
room-then-drop rule as the bulk sync. The lists of a chunk's arrivals in time order are made only
when syncs take few enough packets, and come often enough to repay making the lists; otherwise
every sync runs vectorised over the relays. The chunk keeps them (``Chunk.time_order_lists``), so
the banks of later episodes on the same plan (a training world reused) find them made.

With few relays (``STEPPED_MAX_RELAYS``) and a known step (the model's slot), syncs one step apart
(the model's slots between recharges) read each relay's next arrival index from a table made
ahead for the coming steps: one ``searchsorted`` per relay over a run of step times (the same
float additions the model makes), so a slot's intake is a pass over the relays, with the same
room-then-drop rule. The search runs over a window of the relay's next arrivals, not the whole
chunk (a table's rows stop before the first one a full window cannot vouch for, and the window
doubles); on the chunk's whole arrays a table took half again as long, in cache misses more
than in instructions. A sync off the steps (after a recharge, at the horizon) takes the paths
above (a stepped bank's, one search per relay), and so do banks without a step or with many relays.
The ages of collected packets are kept by a ``LatencyLog``, computed for many collections at once.
"""

from __future__ import annotations

import math
from array import array
from bisect import bisect_left, bisect_right

import numpy as np

from simulator.gallop import gallop
from simulator.latency_log import LatencyLog
from simulator.traffic import TrafficPlan
from simulator.traffic_blocks import Chunk

BULK_SYNC = 256  # arrivals in one sync above which relays are brought up to date all at once
# A sync of all relays at once costs about as much as turning this many arrivals into the lists
# the packet loop reads; the lists are made once light syncs look frequent enough to repay them.
LIST_COST_SYNCS = 1000
STEPPED_MAX_RELAYS = 16  # up to this many relays, per-relay searches beat the paths that scan arrivals
STEPPED_TABLE_STEPS = 64  # steps of one table (its cost grows with its rows; recharges cut runs short)
STEPPED_WINDOW = 256  # a table's first search window, in arrivals per relay
_NONE = np.zeros(0)


class RelayBank:
    def __init__(self, plan: TrafficPlan, step_s: float | None = None):
        """``step_s``: the interval of most syncs (the model's slot), for the stepped intake."""
        k = len(plan.relays)
        self.count = k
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
        self.head_taken = [0] * k  # bits already collected of the head packet
        self.now = -1.0  # not synced yet
        self._high = -1.0  # the latest time synced to (a later sync to an earlier time changes nothing)
        self._latencies = LatencyLog()  # ages of the packets completed, in collection order
        # Arrival times of the packets still buffered from chunks already let go, oldest first.
        self._carry = [_NONE] * k
        self._carry_head = [0] * k
        self._received_before = [0] * k  # packets of the chunks already let go
        self._energy_table = plan.energy_table
        self._key_counts = np.zeros(len(self._energy_table), dtype=np.int64)  # packets per energy row
        self._step = step_s if step_s is not None and step_s > 0 and k <= STEPPED_MAX_RELAYS else None
        if self._step is not None:
            self._steps = np.full(STEPPED_TABLE_STEPS, self._step)  # the step table's increments
        self._window = STEPPED_WINDOW  # arrivals per relay a step table searches (doubles when short)
        self._chunks = plan.chunks()
        self._load(next(self._chunks))

    def _load(self, chunk: Chunk) -> None:
        k = self.count
        self._chunk = chunk
        self.times = chunk.time  # relay-major: each relay's arrivals contiguous, in time order
        self.seg_start = chunk.seg_start[:-1]
        self._seg_end_a = chunk.seg_start[1:]
        self.dropped = np.zeros(len(self.times), dtype=bool)
        self.next_idx = self.seg_start.tolist()  # first arrival of each relay not yet taken in
        self.head_idx = self.seg_start.tolist()  # oldest packet of this chunk possibly still buffered
        self._maybe_dropped = [False] * k  # a dropped packet may lie between head and next arrival
        # the chunk in time order as lists: made when needed, or already made for another bank
        self._arrival_time: list[float] | None = None
        self._arrival_relay: list[int] | None = None
        self._arrival_after: array | None = None
        if chunk.made_time_order_lists():
            self._arrival_time, self._arrival_relay, self._arrival_after = chunk.time_order_lists
        self._cursor: int | None = 0  # arrivals of the chunk taken in (a prefix of its time order)
        self._previous = chunk.start_s
        # (room, buffered, next_idx, dropped_count) as arrays, while they equal the lists: bulk
        # syncs in a row need no conversions (None: to be made from the lists)
        self._mirror: tuple[np.ndarray, ...] | None = None
        # the stepped intake's table: the step times, and at each one every relay's next_idx
        self._step_times: list[float] = []
        self._step_rows: list[list[int]] = []
        self._step_at = 0  # the table's next row
        self._relay_times: list[tuple[np.ndarray, int]] | None = None  # (arrivals, first index) per relay

    def _retire(self) -> None:
        """Every arrival of the chunk is taken in: keep the buffered ones' times, let the chunk go."""
        self._latencies.settle(self.times)  # the runs noted index this chunk's times
        times, dropped = self.times, self.dropped
        for r in range(self.count):
            lo, hi = self.head_idx[r], self.next_idx[r]
            if hi > lo:
                held = times[lo:hi][~dropped[lo:hi]] if self._maybe_dropped[r] else times[lo:hi]
                if len(held):
                    rest = self._carry[r][self._carry_head[r]:]
                    self._carry[r] = np.concatenate([rest, held]) if len(rest) else held.copy()
                    self._carry_head[r] = 0
            self._received_before[r] += hi - int(self.seg_start[r])
        self._key_counts += np.bincount(self._chunk.key, minlength=len(self._key_counts))

    @property
    def latencies(self) -> list[np.ndarray]:
        """The ages in seconds of the packets collected, in collection order (arrays of one or more
        collections each)."""
        return self._latencies.arrays(self.times)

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
        at = self._step_at
        if at < len(self._step_times) and self._step_times[at] == t and t > self._high:
            # The stepped table's next row (made within the chunk and the horizon). ``_previous``
            # is left alone: only ``_lists_pay`` reads it, and never for a stepped bank.
            self.now = self._high = t
            self._step_at = at + 1
            self._cursor = None  # made again from next_idx if another path needs it
            self._advance(enumerate(self._step_rows[at]))
            return
        if t == self.now:
            return
        if t > self._horizon + 1e-6:
            raise ValueError(f"relays: cannot advance to {t} s, traffic was generated up to {self._horizon} s")
        start = self._chunk.start_s
        self._previous = self.now if self.now > start else start
        stepped = self._step is not None and self.now + self._step == t
        self.now = t
        if t <= self._high:  # a sync back in time: every arrival up to t is in already
            return
        self._high = t
        while t >= self._chunk.end_s:
            self._take_in(math.inf)
            self._retire()
            self._load(next(self._chunks))
        if stepped:  # (off the table: its rows take the path above) a run of steps starts, or goes on
            # past the table: a table for it, its first row taken now
            self._make_step_table(t)
            self._step_at = 1
            self._cursor = None
            self._advance(enumerate(self._step_rows[0]))
            return
        self._take_in(t)

    def _next_index_columns(self, times: np.ndarray) -> list[np.ndarray]:
        """Per relay, its index after its last arrival at or before each of ``times``."""
        return [arrivals.searchsorted(times, side="right") + first for arrivals, first in self._per_relay_arrivals()]

    def _per_relay_arrivals(self) -> list[tuple[np.ndarray, int]]:
        """Each relay's arrivals in the chunk (a view) and the index of its first (made once per chunk)."""
        if self._relay_times is None:
            seg = self._chunk.seg_start.tolist()
            self._relay_times = [(self.times[a:b], a) for a, b in zip(seg, seg[1:])]
        return self._relay_times

    def _next_indices(self, times: np.ndarray) -> np.ndarray:
        """(len(times), K): ``_next_index_columns`` as a matrix."""
        return np.stack(self._next_index_columns(times), axis=1) if self.count else np.zeros((len(times), 0), dtype=np.int64)

    def _make_step_table(self, t: float) -> None:
        """The table for syncs at t, t + step, ... (within the chunk and the horizon)."""
        steps = self._steps  # [t, step, step, ...]: cumsum adds one step at a time, as the model
        steps[0] = t  # advances its clock, so the times compare equal (one that did not would only miss the table)
        times = steps.cumsum()
        listed = times.tolist()
        n = min(bisect_left(listed, self._chunk.end_s), bisect_right(listed, self._horizon + 1e-6))
        self._step_times = listed[:n]
        if not self.count:
            self._step_rows = [()] * n
            return
        while True:
            counts, exact = self._window_counts(times[:n])
            if exact < n:  # a window ran out before the table's end: wider ones from now on
                self._window *= 2
            if exact:
                break
        del self._step_times[exact:]
        # rows straight from the per-relay counts: a row is each relay's next_idx after its step
        self._step_rows = (counts[:, :exact] + np.array(self.next_idx)[:, None]).T.tolist()

    def _window_counts(self, times: np.ndarray) -> tuple[np.ndarray, int]:
        """(K, len(times)): per relay, its new arrivals at or before each of ``times``, searched in a
        window of its next ``_window`` arrivals (a search over a few hundred times, not the whole
        chunk's); and how many leading times are exact (a count that reaches the end of a full
        window may miss arrivals past it)."""
        window, exact = self._window, len(times)
        columns = []
        for (arrivals, first), at in zip(self._per_relay_arrivals(), self.next_idx):
            seen = arrivals[at - first:at - first + window]
            counts = seen.searchsorted(times, side="right")
            if len(seen) == window and counts[-1] == window:
                exact = min(exact, int(counts.searchsorted(window)))
            columns.append(counts)
        return np.array(columns), exact

    def _advance(self, newest) -> None:
        """Take in each relay's new arrivals, given as (relay, index after its last one) pairs:
        room first, the rest dropped."""
        self._mirror = None  # only the lists change
        room, buffered, nxt, pkt = self.room, self.buffered, self.next_idx, self._pkt
        for r, last in newest:
            n = last - nxt[r]
            if n:
                free = room[r]
                if n <= free:
                    room[r] = free - n
                    buffered[r] += n * pkt[r]
                else:
                    self._drop_overflow(r, n)
                nxt[r] = last

    def _lists_pay(self, t: float) -> bool:
        """Would syncs as far apart as this one, over the rest of the chunk, repay making the lists?
        Never for a stepped bank: its syncs read the table, the few others are not worth the lists."""
        if self._step is not None:
            return False
        gap = t - self._previous
        left = min(self._chunk.end_s, self._horizon) - self._previous
        return gap <= 0 or left / gap * LIST_COST_SYNCS >= len(self.times) - self._taken()

    def _taken(self) -> int:
        """The cursor: arrivals of the chunk taken in (made from next_idx after stepped syncs)."""
        if self._cursor is None:
            self._cursor = sum(self.next_idx) - int(self.seg_start.sum())
        return self._cursor

    def _take_in(self, t: float) -> None:
        if self._step is not None and self._arrival_time is None:
            # a stepped bank never makes the lists (``_lists_pay``): its few syncs off the table are
            # per-relay searches, with no need of the chunk sorted in time order to count them
            self._sync_bulk(t, None)
            return
        start = self._taken()
        if self._arrival_time is not None:
            end = bisect_right(self._arrival_time, t, start)
        else:
            end = int(np.searchsorted(self._chunk.sorted_time, t, side="right"))  # sorted once per chunk, when first needed
        if end == start:
            return
        if end - start > BULK_SYNC or (self._arrival_time is None and not self._lists_pay(t)):  # many, or a heavy chunk
            self._sync_bulk(t, end)
            return
        if self._arrival_time is None:  # each arrival's index + 1 is its relay's next_idx once taken in
            self._arrival_time, self._arrival_relay, self._arrival_after = self._chunk.time_order_lists
        # Per relay that got packets, the index after its last one (a dict keeps a key's last
        # value): its arrivals are the contiguous run from next_idx, so n = last - next_idx.
        self._advance(dict(zip(self._arrival_relay[start:end], self._arrival_after[start:end])).items())
        self._cursor = end

    def _drop_overflow(self, r: int, n: int) -> None:
        """Relay r's n new packets overflow: the first ``room`` are taken in, the rest dropped."""
        free = self.room[r]
        lost = n - free
        self.buffered[r] += free * self._pkt[r]
        self.room[r] = 0
        first_lost = self.next_idx[r] + free
        self.dropped[first_lost:first_lost + lost] = True
        self.dropped_count[r] += lost
        self.dropped_total_bits += lost * self._pkt[r]
        self._maybe_dropped[r] = True

    def _sync_bulk(self, t: float, end: int | None) -> None:
        """``sync`` for many arrivals (a long gap, or heavy traffic): all relays at once.

        Nothing leaves a buffer during a sync and a relay's packets are all the same size, so of a
        relay's n new packets the first ``room`` are taken in and the rest dropped, exactly as the
        packet loop would. Each relay's n comes from a search of its arrivals: with few relays one
        ``searchsorted`` each, otherwise a galloping search run for all relays together
        (comparisons on the exact times, O(log n) vector steps). ``end``: the arrivals of the chunk
        taken in once done (its time-order cursor), or None when not known (made from next_idx).
        """
        if self._mirror is None:
            self._mirror = tuple(np.array(x, dtype=np.int64) for x in (self.room, self.buffered, self.next_idx, self.dropped_count))
        room, buffered, before, dropped_count = self._mirror
        lo = self._next_indices(np.array([t]))[0] if self.count <= STEPPED_MAX_RELAYS else gallop(self.times, before, self._seg_end_a, t)
        n = lo - before
        taken = np.minimum(room, n)
        lost = n - taken
        pkt = self.packet_bits
        first_lost = before + taken
        room -= taken
        buffered += taken * pkt
        before[:] = lo
        # in place: the model holds on to these lists
        self.room[:] = room.tolist()
        self.buffered[:] = buffered.tolist()
        self.next_idx[:] = lo.tolist()
        if lost.any():
            dropped_count += lost
            self.dropped_count[:] = dropped_count.tolist()
            self.dropped_total_bits += int((lost * pkt).sum())
            hit = np.flatnonzero(lost)
            runs = lost[hit]
            # every relay's dropped run at once: run starts, each repeated, plus offsets within runs
            offset = np.arange(int(runs.sum())) - np.repeat(np.cumsum(runs) - runs, runs)
            self.dropped[np.repeat(first_lost[hit], runs) + offset] = True
            for r in hit.tolist():
                self._maybe_dropped[r] = True
        self._cursor = end

    def collect(self, k: int, budget_bits: int, t: float) -> int:
        """Move up to ``budget_bits`` from relay k's buffer (FIFO); returns the bits collected."""
        take = min(budget_bits, self.buffered[k])
        if take <= 0:
            return 0
        pkt = self._pkt[k]
        done_bits = self.head_taken[k] + take
        completed = done_bits // pkt
        carry, ch = self._carry[k], self._carry_head[k]
        if completed and ch < len(carry):  # the oldest packets are those carried over
            n = min(completed, len(carry) - ch)
            self._latencies.add(t - carry[ch:ch + n], self.times)
            completed -= n
            if ch + n == len(carry):
                self._carry[k], self._carry_head[k] = _NONE, 0
            else:
                self._carry_head[k] = ch + n
        lo, hi = self.head_idx[k], self.next_idx[k]
        if completed and self._maybe_dropped[k]:
            held = lo + np.flatnonzero(~self.dropped[lo:hi])  # buffered packets, oldest first
            self._latencies.add(t - self.times[held[:completed]], self.times)
            self.head_idx[k] = int(held[completed]) if completed < len(held) else hi
        elif completed:
            self._latencies.add_run(t, lo, completed)
            self.head_idx[k] = lo + completed
        self.head_taken[k] = done_bits % pkt
        self.buffered[k] -= take
        self.collected[k] += take
        if self.buffered[k] == 0:  # nothing held: whatever lies before the next arrival was dropped
            self._maybe_dropped[k] = False
            self.head_idx[k] = self.next_idx[k]
        self.room[k] = (self._cap[k] - self.buffered[k]) // pkt
        if self._mirror is not None:
            self._mirror[0][k], self._mirror[1][k] = self.room[k], self.buffered[k]
        return take

    def received_packets(self) -> np.ndarray:
        return np.array(self._received_before, dtype=np.int64) + np.array(self.next_idx, dtype=np.int64) - self.seg_start

    def generated_bits(self) -> np.ndarray:
        return self.received_packets() * self.packet_bits

    def received_node_energy_j(self) -> float:
        """Radio energy the IoT nodes spent on every packet generated so far (exactly rounded sum)."""
        keys = self._chunk.key
        now = [keys[s:e] for s, e in zip(self.seg_start.tolist(), self.next_idx)]
        counts = self._key_counts + np.bincount(np.concatenate(now), minlength=len(self._key_counts))
        used = counts > 0
        return math.fsum((counts[used] * self._energy_table[used]).tolist())
