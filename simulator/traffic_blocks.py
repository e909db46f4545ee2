"""Packet arrivals drawn block by block of simulated time, each block from its own random stream.

The horizon is cut into fixed blocks (their number depends on the scenario only: about
``BLOCK_DRAWS`` thinning candidates each). Block ``b``'s draws come from a generator keyed by
``(packet seed, b)`` (``numpy.random.SeedSequence`` with ``spawn_key``), so a block's arrivals do
not depend on which blocks were drawn before it or together with it: a chunk of any number of
blocks gives exactly the arrivals of those blocks drawn one at a time.

Within a block, each membership (a stretch of time a node spends in one cluster) that overlaps the
block draws thinning candidates at its cluster's largest rate over the overlap (Lewis and Shedler
1979), each kept with probability ``rate(t) / max rate``. Memberships that cover the whole block are
exchangeable within their cluster: the memberships that cover the whole horizon draw together, one
Poisson count per cluster (the sum of independent Poisson counts), each candidate given to one of
them uniformly (which splits the count back into independent Poisson counts). Only memberships
that start or end inside the horizon (migrations, late clusters) draw their counts one by one. The
cost of a block is thus O(candidates + relays + such memberships).
"""

from __future__ import annotations

import math
from array import array
from dataclasses import dataclass
from functools import cached_property
from typing import Iterator

import numpy as np

BLOCK_DRAWS = 2_000_000  # thinning candidates per block (about 60 MB of temporary arrays)


@dataclass(frozen=True)
class Chunk:
    """The arrivals with ``start_s <= time < end_s``, relay-major (each relay's in time order)."""

    start_s: float
    end_s: float  # math.inf for the last chunk
    time: np.ndarray  # float64 seconds
    seg_start: np.ndarray  # (K + 1,) relay r's arrivals are time[seg_start[r]:seg_start[r + 1]]
    key: np.ndarray  # int64 row of the plan's energy table (the arrival's membership)

    @property
    def relay(self) -> np.ndarray:
        return np.repeat(np.arange(len(self.seg_start) - 1), np.diff(self.seg_start))

    # What the relay banks derive from a chunk, made once: the episodes that reuse a plan (a
    # training world) share them.
    @cached_property
    def sorted_time(self) -> np.ndarray:
        """The arrival times in time order (read-only)."""
        t = np.sort(self.time)
        t.flags.writeable = False
        return t

    @cached_property
    def time_order_lists(self) -> tuple[list[float], list[int], array]:
        """The arrivals in time order, as Python lists for the relays' packet loop: the times, the
        relays, and each arrival's index in ``time`` plus one."""
        order = np.argsort(self.time, kind="stable")
        return self.time[order].tolist(), self.relay[order].tolist(), array("q", (order + 1).astype(np.int64).tobytes())

    def made_time_order_lists(self) -> bool:
        return "time_order_lists" in self.__dict__


class PacketBlocks:
    """Draws the packet arrivals of memberships (cluster, start, end) block by block."""

    def __init__(self, rates: list, max_rate: np.ndarray, cluster: np.ndarray, t0: np.ndarray, t1: np.ndarray,
                 horizon_s: float, seed: np.random.SeedSequence):
        self.rates = rates  # per relay, the vectorised rate function
        self.max_rate = np.asarray(max_rate, dtype=float)
        self.k = len(rates)
        cluster, t0, t1 = np.asarray(cluster), np.asarray(t0, dtype=float), np.asarray(t1, dtype=float)
        # Memberships that cover the whole horizon draw together, per cluster; the others (born
        # late, or ended or started by a migration) one by one. Both grouped by cluster, once.
        steady = (t0 <= 0.0) & (t1 >= horizon_s)
        self._steady = np.flatnonzero(steady)
        self._steady = self._steady[np.argsort(cluster[self._steady], kind="stable")]
        self._steady_n = np.bincount(cluster[self._steady], minlength=self.k)
        self._steady_first = np.concatenate([[0], np.cumsum(self._steady_n)[:-1]])
        edge = np.flatnonzero(~steady)
        self._edge = edge[np.argsort(cluster[edge], kind="stable")]
        self._edge_cluster, self._edge_t0, self._edge_t1 = cluster[self._edge], t0[self._edge], t1[self._edge]
        self._seed = seed
        draws = float((self.max_rate[cluster] * np.maximum(t1 - t0, 0.0)).sum())
        n = max(1, math.ceil(draws / BLOCK_DRAWS))
        self.edges = np.linspace(0.0, float(horizon_s), n + 1)

    @property
    def blocks(self) -> int:
        return len(self.edges) - 1

    def _rng(self, b: int) -> np.random.Generator:
        seq = np.random.SeedSequence(self._seed.entropy, spawn_key=(*self._seed.spawn_key, b))
        return np.random.default_rng(seq)

    def block(self, b: int) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per relay, (times in order, memberships) of the arrivals of block b."""
        b0, b1 = float(self.edges[b]), float(self.edges[b + 1])
        rng = self._rng(b)
        # Steady memberships: a Poisson count per cluster, each candidate to one of them uniformly.
        # Their times are independent of which membership and which thinning draw they pair with,
        # so sorting the times alone (not the triples) gives the same process, at a sort's cost.
        counts = rng.poisson(self.max_rate * (b1 - b0) * self._steady_n)
        s_cluster = np.repeat(np.arange(self.k), counts)
        s_member = self._steady[self._steady_first[s_cluster] + rng.integers(0, np.maximum(self._steady_n, 1)[s_cluster])]
        s_time = b0 + rng.random(len(s_member)) * (b1 - b0)
        # Other memberships: each its own count over its overlap with the block.
        lo, hi = np.maximum(self._edge_t0, b0), np.minimum(self._edge_t1, b1)
        part = np.flatnonzero(hi > lo)
        span = (hi - lo)[part]
        e_counts = rng.poisson(self.max_rate[self._edge_cluster[part]] * span)
        e_pick = np.repeat(part, e_counts)
        e_time = lo[e_pick] + rng.random(len(e_pick)) * np.repeat(span, e_counts)
        s_u = rng.random(len(s_member))
        e_u = rng.random(len(e_pick))
        s_bounds = np.concatenate([[0], np.cumsum(counts)])
        e_bounds = np.searchsorted(self._edge_cluster[e_pick], np.arange(self.k + 1))
        e_member = self._edge[e_pick]
        out = []
        for r in range(self.k):
            s = slice(s_bounds[r], s_bounds[r + 1])
            t, u, m = np.sort(s_time[s]), s_u[s], s_member[s]
            if e_bounds[r + 1] > e_bounds[r]:
                e = slice(e_bounds[r], e_bounds[r + 1])
                t, u, m = np.concatenate([t, e_time[e]]), np.concatenate([u, e_u[e]]), np.concatenate([m, e_member[e]])
                keep = u * self.max_rate[r] < self.rates[r](t)
                t, m = t[keep], m[keep]
                order = np.argsort(t, kind="stable")
                t, m = t[order], m[order]
            else:
                keep = u * self.max_rate[r] < self.rates[r](t)
                t, m = t[keep], m[keep]
            out.append((t, m))
        return out

    def chunks(self, blocks_per_chunk: int = 1) -> Iterator[Chunk]:
        """The arrivals, ``blocks_per_chunk`` blocks at a time."""
        if blocks_per_chunk < 1:
            raise ValueError(f"blocks_per_chunk: must be at least 1, got {blocks_per_chunk}")
        n = self.blocks
        for first in range(0, n, blocks_per_chunk):
            last = min(first + blocks_per_chunk, n)
            parts = [self.block(b) for b in range(first, last)]
            times = [np.concatenate([p[r][0] for p in parts]) for r in range(self.k)]
            keys = [np.concatenate([p[r][1] for p in parts]) for r in range(self.k)]
            seg = np.concatenate([[0], np.cumsum([len(t) for t in times])]).astype(np.int64)
            yield Chunk(
                start_s=float(self.edges[first]),
                end_s=math.inf if last == n else float(self.edges[last]),
                time=np.concatenate(times) if times else np.zeros(0),
                seg_start=seg,
                key=np.concatenate(keys).astype(np.int64) if keys else np.zeros(0, np.int64),
            )
