"""The map-centred observation of the four-move ``dqn-map`` planner, from the Observation contract
plus the node's own visit history.

As in Bayerlein et al.'s data-harvesting DDQN (hbayerlein/uav_data_harvesting), the grid is drawn
as channels and centred on the node; the network sees two views of it, both of a fixed size
whatever the grid (8-60 cells a side or any other) and K:

* the **local map**: the LOCAL x LOCAL cells around the node, uncompressed (cells off the grid are
  0 in every channel, so the ``inside`` channel marks the border);
* the **global map**: the whole centred map (2m - 1 cells a side, the node in the middle) pooled
  by area to GLOBAL x GLOBAL; each pooled pixel covers (2m - 1) / GLOBAL cells. Channels that
  count things (safe spots, relay fill, inflow) are summed over a pixel and written as
  log(1 + sum), the others (inside, reach, visits) averaged.

Channels (``CHANNELS``, the order is part of ``MAP_VERSION``), per cell:

0. ``inside``  1 on the grid, 0 off it (obstacles would go here too: the simulator has none);
1. ``safe``    1 on a safe spot (pad);
2. ``fill``    a relay's buffered / capacity on its cell;
3. ``inflow``  a relay's estimated inflow (``encoding_features.inflow``) as the share of its
   buffer that fills in 100 slots (at most 1), on its cell;
4. ``reach``   the fill the node could collect standing here: log(1 + the sum of the fills of the
   relays whose link range covers the cell) (range as the simulator's: dx^2 + dy^2 <= range^2);
5. ``visits``  the node's visit history (``VisitHistory``): at every decision every cell is
   multiplied by HISTORY_DECAY and then the node's cell is set to 1, so a cell last visited n
   decisions ago reads HISTORY_DECAY ** n. A loop shows up as a trail of high values.

Then N_SCALARS numbers: the 16 shared ``global_features`` (energy left, spare slots beyond the
way home, time of day, time left, fills, the cost of a hover against a move...), the move mask,
and four platform numbers: link range / 3, grid size / 60, parking energy / move energy and the
share of a buffer one slot's link can carry (all at most 1).

The history is the only state: the env and the planner each keep one ``VisitHistory`` per
episode and update it with every observation they encode, so the same episode encodes to the same
numbers in the env, in-process and through a service session.
"""

from __future__ import annotations

from weakref import WeakKeyDictionary

import numpy as np

from planners.dqn.encoding import N_MOVES, move_mask
from planners.dqn.encoding_features import N_GLOBAL, SCALAR, Inputs, global_features, inflow
from planners.dqn.encoding_geometry import Layout, allowed_flags, layout_of
from planners.navigation import slot_energy
from simulator.moves import MOVE_ORDER, Move
from simulator.observation import Observation

__all__ = ["CHANNELS", "GLOBAL", "HISTORY_DECAY", "LOCAL", "MAP_DIM", "MAP_VERSION", "N_CHANNELS", "N_SCALARS",
           "VisitHistory", "encode_map", "split_map"]

MAP_VERSION = "map-v1"
CHANNELS = ("inside", "safe", "fill", "inflow", "reach", "visits")
N_CHANNELS = len(CHANNELS)
LOCAL = 11  # local map side, odd: the node is at (LOCAL // 2, LOCAL // 2)
GLOBAL = 12  # pooled global map side
HISTORY_DECAY = 0.9
FORGOTTEN = 1e-30  # large grids' sparse views leave out visit values below this (see VisitHistory.nonzero)
INFLOW_SLOTS = 100
N_SCALARS = N_GLOBAL + N_MOVES + 4
LOCAL_SIZE = N_CHANNELS * LOCAL * LOCAL
GLOBAL_SIZE = N_CHANNELS * GLOBAL * GLOBAL
MAP_DIM = LOCAL_SIZE + GLOBAL_SIZE + N_SCALARS
_SUMMED = np.array([c in ("safe", "fill", "inflow") for c in CHANNELS])
_HOVER = MOVE_ORDER.index(Move.hover)


class VisitHistory:
    """The node's visit history over one episode: decays by HISTORY_DECAY per decision, the node's
    cell set to 1 (see the module docstring). A new episode needs a new history."""

    def __init__(self) -> None:
        self.grid: np.ndarray | None = None
        self._seen: dict[int, None] = {}  # flat cells visited, least recently first

    def visit(self, obs: Observation) -> np.ndarray:
        m = obs.grid_size
        if self.grid is None or self.grid.shape[0] != m:
            self.grid = np.zeros((m, m), dtype=np.float32)
            self._seen = {}
        else:
            self.grid *= np.float32(HISTORY_DECAY)
        x, y = obs.position
        self.grid[x, y] = 1.0
        self._seen.pop(x * m + y, None)
        self._seen[x * m + y] = None
        return self.grid

    def nonzero(self) -> tuple[np.ndarray, np.ndarray]:
        """The flat cells of the grid of at least FORGOTTEN and their values (least recently
        visited first), without a scan of the grid. A cell falls below it about 650 decisions
        after its last visit, and is forgotten then (float32 never decays it to 0: the smallest
        subnormal times 0.9 rounds back to itself)."""
        cells = np.fromiter(self._seen, dtype=np.int64, count=len(self._seen))
        values = self.grid.reshape(-1)[cells]
        kept = values >= FORGOTTEN
        gone = int(np.argmax(kept)) if kept.any() else len(cells)  # the oldest come first, and decay first
        for cell in cells[:gone].tolist():
            del self._seen[cell]
        return cells[gone:], values[gone:]


# Grids from this side on are encoded from each channel's nonzero cells (``_sparse_maps``), which
# costs about 0.2 ms a decision whatever the grid; the dense path pools all 6 x m x m cells (1.5 ms
# on a 500 grid single-threaded, several times that in CPU time with BLAS threads; 0.12 ms at 100,
# where it is the cheaper: bench/map_encoding.py). Below it nothing changed: the dense numbers, on
# which the shipped model was trained (generated worlds have 8-60 cells a side).
SPARSE_FROM = 200

# Above this many (cell, relay) entries the link coverage is kept as the pairs of the range disks:
# a dense float32 (cells, K) matrix of a 500 x 500 grid with 1,000 relays took 1 GB (a review found
# a 4.3 GB peak). Below it the matrix is kept, and its product is the one the shipped model saw.
DENSE_COVERAGE_LIMIT = 4_000_000


class _Static:
    """What a layout fixes: the grid's static channels, relay cells and link coverage."""

    def __init__(self, lay: Layout):
        m = self.m = lay.m
        self.base = np.zeros((N_CHANNELS, m, m), dtype=np.float32)
        self.base[0] = 1.0
        for x, y in lay.spots:
            self.base[1, x, y] = 1.0
        rx, ry = np.asarray(lay.relay_x, dtype=np.int64), np.asarray(lay.relay_y, dtype=np.int64)
        self.relay_cell = rx * m + ry
        r2 = lay.radius * lay.radius + 1e-9
        if m * m * len(rx) <= DENSE_COVERAGE_LIMIT and m < SPARSE_FROM:
            cx, cy = np.divmod(np.arange(m * m), m)
            covered = (cx[:, None] - rx) ** 2 + (cy[:, None] - ry) ** 2 <= r2  # (cells, K)
            self.coverage, self.pairs = covered.astype(np.float32), None
        else:  # (cell, relay) pairs of the range disks: K x pi r^2 entries, not cells x K
            reach = int(np.floor(lay.radius + 1e-9))
            dx, dy = (a.ravel() for a in np.mgrid[-reach:reach + 1, -reach:reach + 1])
            near = dx * dx + dy * dy <= r2
            dx, dy = dx[near], dy[near]
            px, py = rx[:, None] + dx, ry[:, None] + dy  # (K, disk)
            inside = (px >= 0) & (px < m) & (py >= 0) & (py < m)
            relay = np.broadcast_to(np.arange(len(rx))[:, None], px.shape)[inside]
            self.coverage, self.pairs = None, ((px * m + py)[inside], relay)
            # the covered cells once each, and for each pair the index of its cell among them
            self.covered, self.pair_cell = np.unique(self.pairs[0], return_inverse=True)
        spots = np.flatnonzero(self.base[1])
        self.safe_cells = (spots, self.base[1].reshape(-1)[spots])
        self.pool = _pool_matrix(2 * m - 1, GLOBAL)  # (GLOBAL, 2m - 1)
        self.mean_scale = (GLOBAL / (2 * m - 1)) ** 2


def _pool_matrix(n: int, g: int) -> np.ndarray:
    """(g, n): row j is the overlap of each unit cell [i, i + 1) with the bin [j n / g, (j + 1) n / g)."""
    edges = np.arange(g + 1) * (n / g)
    lo, hi = edges[:-1, None], edges[1:, None]
    i = np.arange(n)[None, :]
    return np.clip(np.minimum(hi, i + 1) - np.maximum(lo, i), 0.0, None).astype(np.float32)


# Layout -> its _Static, alive as long as the layout is: the encoder's byte-bounded layout cache
# (encoding_geometry) decides how many are kept.
_STATIC: WeakKeyDictionary = WeakKeyDictionary()


def _static(lay: Layout) -> _Static:
    found = _STATIC.get(lay)
    if found is None:
        found = _STATIC[lay] = _Static(lay)
    return found


def _relay_values(obs: Observation) -> tuple[np.ndarray, np.ndarray]:
    """Each relay's fill and its inflow share (channels ``fill`` and ``inflow``), float32."""
    rel = obs.relays
    buffered = np.asarray(rel.buffered_bits, dtype=np.float64)
    capacity = np.asarray(rel.capacity_bits, dtype=np.float64)
    last = np.array([np.nan if t is None else t for t in rel.last_collected_s], dtype=np.float64)
    since = np.where(np.isnan(last), obs.time_s, obs.time_s - last)
    fills_per_h, _ = inflow(np, buffered, capacity, since, obs.slot_s)
    share = np.minimum(1.0, fills_per_h * obs.slot_s / 3600.0 * INFLOW_SLOTS)
    return (buffered / capacity).astype(np.float32), share.astype(np.float32)


def _grid_channels(obs: Observation, st: _Static, visits: np.ndarray) -> np.ndarray:
    rel = obs.relays
    grid = st.base.copy()
    if len(rel):
        fill, share = _relay_values(obs)
        flat = grid.reshape(N_CHANNELS, -1)
        np.add.at(flat[2], st.relay_cell, fill)
        np.add.at(flat[3], st.relay_cell, share)
        if st.pairs is None:
            flat[4] = np.log1p(st.coverage @ fill)
        else:
            cell, relay = st.pairs
            summed = np.bincount(cell, weights=fill[relay], minlength=st.m * st.m)
            flat[4] = np.log1p(summed.astype(np.float32))
    grid[5] = visits
    return grid


def _local(grid: np.ndarray, x: int, y: int) -> np.ndarray:
    m, h = grid.shape[1], LOCAL // 2
    out = np.zeros((N_CHANNELS, LOCAL, LOCAL), dtype=np.float32)
    x0, x1, y0, y1 = max(0, x - h), min(m, x + h + 1), max(0, y - h), min(m, y + h + 1)
    out[:, x0 - x + h : x1 - x + h, y0 - y + h : y1 - y + h] = grid[:, x0:x1, y0:y1]
    return out


def _global(grid: np.ndarray, st: _Static, x: int, y: int) -> np.ndarray:
    """The grid placed in the centred (2m - 1)-cell map (node in the middle), area-pooled."""
    m = st.m
    px = st.pool[:, m - 1 - x : 2 * m - 1 - x]  # (GLOBAL, m): the columns the grid lands on
    py = st.pool[:, m - 1 - y : 2 * m - 1 - y]
    pooled = px @ grid @ py.T  # (C, GLOBAL, GLOBAL): sums over each pixel
    pooled[_SUMMED] = np.log1p(pooled[_SUMMED])
    pooled[~_SUMMED] *= np.float32(st.mean_scale)
    return pooled


def _entries(obs: Observation, st: _Static, history: VisitHistory) -> list[tuple[np.ndarray, np.ndarray]]:
    """For channels 1-5 (not ``inside``), the flat cells and float32 values of their nonzero cells:
    what ``_grid_channels`` writes, without the m x m grid."""
    none = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.float32))
    out = [st.safe_cells, none, none, none]
    if len(obs.relays):
        fill, share = _relay_values(obs)
        summed = np.bincount(st.pair_cell, weights=fill[st.pairs[1]], minlength=len(st.covered))
        out[1:] = [(st.relay_cell, fill), (st.relay_cell, share), (st.covered, np.log1p(summed.astype(np.float32)))]
    out.append(history.nonzero())
    return out


def _sparse_maps(obs: Observation, st: _Static, history: VisitHistory) -> tuple[np.ndarray, np.ndarray]:
    """The local and the pooled global map of a large grid, from the channels' nonzero cells."""
    m, h, (x, y) = st.m, LOCAL // 2, obs.position
    local = np.zeros((N_CHANNELS, LOCAL, LOCAL), dtype=np.float32)
    x0, x1, y0, y1 = max(0, x - h), min(m, x + h + 1), max(0, y - h), min(m, y + h + 1)
    local[0, x0 - x + h : x1 - x + h, y0 - y + h : y1 - y + h] = 1.0
    px, py = st.pool[:, m - 1 - x : 2 * m - 1 - x], st.pool[:, m - 1 - y : 2 * m - 1 - y]
    pooled = np.empty((N_CHANNELS, GLOBAL, GLOBAL), dtype=np.float32)
    pooled[0] = np.outer(px.sum(axis=1), py.sum(axis=1))
    for c, (cells, values) in enumerate(_entries(obs, st, history), start=1):
        cx, cy = np.divmod(cells, m)
        near = (np.abs(cx - x) <= h) & (np.abs(cy - y) <= h)
        np.add.at(local[c], (cx[near] - x + h, cy[near] - y + h), values[near])
        pooled[c] = (px[:, cx] * values) @ py[:, cy].T
    pooled[_SUMMED] = np.log1p(pooled[_SUMMED])
    pooled[~_SUMMED] *= np.float32(st.mean_scale)
    return local, pooled


def _scalars(obs: Observation, lay: Layout, mask: np.ndarray) -> list[float]:
    t, row = lay.row(obs)
    rel = obs.relays
    fill = [u / v for u, v in zip(rel.buffered_bits, rel.capacity_bits)]
    allowed = allowed_flags(obs)
    x, y = obs.position
    g = Inputs(grid=t.grid_size, x=x, y=y, energy=obs.energy_j, battery=obs.battery_j, move_j=obs.move_energy_j,
               hover_j=obs.hover_energy_j, per_slot=slot_energy(obs), time_s=obs.time_s, horizon_s=obs.horizon_s,
               hover_allowed=allowed[_HOVER], relays=len(fill), fill_total=sum(fill),
               fill_max=max(fill) if fill else 0.0, safe_steps=t.safe_steps[row], on_safe=t.on_safe[row],
               near_x=t.near_x[row], near_y=t.near_y[row])
    move_j = max(obs.move_energy_j, 1e-9)
    capacity = sum(rel.capacity_bits) / len(fill) if fill else 1.0
    return global_features(SCALAR, g) + [float(v) for v in mask] + [
        min(1.0, obs.range_cells / 3.0),
        min(1.0, obs.grid_size / 60.0),
        min(1.0, obs.park_energy_j / move_j),
        min(1.0, obs.link_rate_bps * obs.slot_s / capacity),
    ]


def encode_map(obs: Observation, history: VisitHistory) -> tuple[np.ndarray, np.ndarray]:
    """Features (MAP_DIM,): local map, global map, scalars, flattened) and the move mask
    (N_MOVES,) of one observation; ``history`` is updated with this observation first."""
    lay = layout_of(obs)
    st = _static(lay)
    x, y = obs.position
    visits = history.visit(obs)
    if st.m >= SPARSE_FROM:
        local, pooled = _sparse_maps(obs, st, history)
    else:
        grid = _grid_channels(obs, st, visits)
        local, pooled = _local(grid, x, y), _global(grid, st, x, y)
    mask = move_mask(obs)
    out = np.empty(MAP_DIM, dtype=np.float32)
    out[:LOCAL_SIZE] = local.ravel()
    out[LOCAL_SIZE : LOCAL_SIZE + GLOBAL_SIZE] = pooled.ravel()
    out[LOCAL_SIZE + GLOBAL_SIZE :] = _scalars(obs, lay, mask)
    return out, mask


def split_map(features: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(local (C, LOCAL, LOCAL), global (C, GLOBAL, GLOBAL), scalars) of one encoded row."""
    local = features[:LOCAL_SIZE].reshape(N_CHANNELS, LOCAL, LOCAL)
    pooled = features[LOCAL_SIZE : LOCAL_SIZE + GLOBAL_SIZE].reshape(N_CHANNELS, GLOBAL, GLOBAL)
    return local, pooled, features[LOCAL_SIZE + GLOBAL_SIZE :]
