"""Per-cell geometry for the DQN encoders (``planners.dqn.encoding``).

Everything geometric the encoders need - steps into each relay's range, steps to the nearest safe
spot, where each move lands - depends only on the cell and the layout (grid size, relay cells,
safe spots, range), not on energy, time or buffers. It is tabulated once per layout for every cell
of the grid, so encoding an observation only looks its cell's row up. A layout too big to tabulate
(a foreign observation may claim any grid) is tabulated for the cells asked about only, with the
same code, so both give the same numbers. Layouts are kept in an LRU bounded in bytes
(``set_cache_budget``; the service sets it to its ``layout_cache_bytes``), as the static
planners' geometry is (``planners.navigation``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any, Sequence

import numpy as np

from planners.layout_cache import LayoutCache
from planners.navigation import reduction_array
from simulator.moves import MOVE_ORDER, Move
from simulator.observation import Observation

EPS = 1e-9
N_MOVES = len(MOVE_ORDER)
# A full table holds about grid_size**2 * (relays + 1) * 6 integers; a bigger layout is tabulated
# per observed cell instead.
TABLE_LIMIT = 1_000_000
# Bytes of one visited cell's tables as lists (measured with tracemalloc on CPython 3.11: 2.4 kB
# plus 112 B per relay), and of a layout besides its arrays; the LRU below bounds their sum. The
# service sets the budget to its layout_cache_bytes. In process, 64 MiB holds the worlds a
# training run steps at once (the shipped trainings: the same time, 570-600 MB peak RSS).
CELL_LIST_BYTES, CELL_LIST_RELAY_BYTES, LAYOUT_BYTES = 2400, 112, 2048
CACHE_BUDGET_BYTES = 64 * 2**20


@dataclass(frozen=True)
class CellTables:
    """One row per tabulated cell (``cell`` axis first); NumPy arrays, or nested lists (``cell_lists``)
    for the one-observation path, where indexing a list costs less than a NumPy call."""

    grid_size: int
    relay_x: Any  # (K,) relay cells
    relay_y: Any
    relay_back: Any  # (K,) bound on the slots from a relay's range to a safe spot
    safe_steps: Any  # (cells,) steps to the nearest safe spot
    near_x: Any  # (cells,) the nearest safe spot (the first of equals)
    near_y: Any
    on_safe: Any  # (cells,) bool
    relay_dist: Any  # (cells, K) Manhattan distance to each relay
    relay_steps: Any  # (cells, K) steps into each relay's range
    step_change: Any  # (cells, K, 4) how each of the four moves changes relay_steps
    move_in_grid: Any  # (cells, N_MOVES) bool: the move stays on the grid
    move_parks: Any  # (cells, N_MOVES) bool: hover on a safe spot
    move_back: Any  # (cells, N_MOVES) steps to a safe spot after the move (clamped to the grid)
    move_geometry: Any  # (cells, N_MOVES, 3) move features: lands on a safe spot, parks, move_back / grid

    def cell_lists(self, row: int, per_relay: dict) -> CellTables:
        """``row``'s tables as lists, at row 0; ``per_relay`` the cell-independent fields as lists."""
        cells = {f.name: getattr(self, f.name)[row:row + 1].tolist() for f in fields(self)
                 if f.name not in PER_RELAY and f.name != "grid_size"}
        return replace(self, **cells, **per_relay)


PER_RELAY = ("relay_x", "relay_y", "relay_back")  # the CellTables fields without a cell axis


def relay_back_of(relay_x: Sequence[int], relay_y: Sequence[int], spots: Sequence[Sequence[int]], radius: float) -> np.ndarray:
    """(K,) a bound on the slots from each relay's range to a safe spot (no cell in it)."""
    rx, ry = np.asarray(relay_x, dtype=np.int64), np.asarray(relay_y, dtype=np.int64)
    sp = np.asarray(spots, dtype=np.int64).reshape(-1, 2)
    to_safe = np.abs(rx[:, None] - sp[:, 0]) + np.abs(ry[:, None] - sp[:, 1])
    return to_safe.min(axis=-1) + int(math.floor(radius + EPS))


def tabulate(m: int, relay_x: Sequence[int], relay_y: Sequence[int], spots: Sequence[Sequence[int]], radius: float,
             cell_x: np.ndarray, cell_y: np.ndarray, relay_back: np.ndarray) -> CellTables:
    """The tables of one layout for the cells (cell_x[i], cell_y[i]); ``relay_back``: ``relay_back_of``'s."""
    big, reduction = reduction_array(radius)
    rx = np.asarray(relay_x, dtype=np.int64)
    ry = np.asarray(relay_y, dtype=np.int64)
    sp = np.asarray(spots, dtype=np.int64).reshape(-1, 2)

    def to_safe(x: np.ndarray, y: np.ndarray) -> np.ndarray:  # (..., spots)
        return np.abs(x[..., None] - sp[:, 0]) + np.abs(y[..., None] - sp[:, 1])

    def to_range(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # (..., K) twice
        dx, dy = np.abs(x[..., None] - rx), np.abs(y[..., None] - ry)
        dist = dx + dy
        return dist, dist - reduction[np.minimum(dx, big), np.minimum(dy, big)]

    d = to_safe(cell_x, cell_y)
    safe_steps = d.min(axis=-1)
    near = sp[np.argmin(d, axis=-1)]
    dist, steps = to_range(cell_x, cell_y)
    deltas = np.array([mv.delta for mv in MOVE_ORDER], dtype=np.int64)
    nx, ny = cell_x[:, None] + deltas[:, 0], cell_y[:, None] + deltas[:, 1]  # (cells, N_MOVES)
    in_grid = (nx >= 0) & (nx < m) & (ny >= 0) & (ny < m)
    nx, ny = np.clip(nx, 0, m - 1), np.clip(ny, 0, m - 1)
    back = to_safe(nx, ny).min(axis=-1)
    hover = np.array([mv is Move.hover for mv in MOVE_ORDER])
    parks = hover & (safe_steps == 0)[:, None]
    geometry = np.stack([(back == 0).astype(np.float64), parks.astype(np.float64), back / m], axis=-1)
    moved_steps = to_range(nx[:, :4], ny[:, :4])[1]  # (cells, 4, K): the four moves, not hover
    return CellTables(
        grid_size=m, relay_x=rx, relay_y=ry, relay_back=relay_back, safe_steps=safe_steps,
        near_x=near[:, 0].copy(), near_y=near[:, 1].copy(), on_safe=safe_steps == 0, relay_dist=dist,
        relay_steps=steps, step_change=(moved_steps - steps[:, None, :]).transpose(0, 2, 1),
        move_in_grid=in_grid, move_parks=parks, move_back=back, move_geometry=geometry,
    )


class Layout:
    """One layout's tables: for every cell of the grid if small enough, else built per call."""

    def __init__(self, m: int, relay_x: tuple, relay_y: tuple, spots: tuple, radius: float):
        self.m, self.relay_x, self.relay_y, self.spots, self.radius = m, relay_x, relay_y, spots, radius
        self.tables: CellTables | None = None
        # One observation's path reads a cell's rows as lists; converted per cell as cells are
        # visited (a whole table costs ~1 s to convert on big layouts, most cells never visited).
        self._cell_lists: dict[int, CellTables] = {}
        self._per_relay: dict | None = None
        self._relay_back = relay_back_of(relay_x, relay_y, spots, radius)  # no cell in it: once per layout
        self._cell_bytes = CELL_LIST_BYTES + CELL_LIST_RELAY_BYTES * len(relay_x)
        self.nbytes = LAYOUT_BYTES  # what this layout holds, as counted by the cache
        self.cached = False  # in the layout cache (LayoutCache sets it); an evicted one keeps no cell lists
        if m * m * (len(relay_x) + 1) <= TABLE_LIMIT:
            cell_x, cell_y = np.divmod(np.arange(m * m, dtype=np.int64), m)  # row = x * m + y
            self.tables = self._tabulate(cell_x, cell_y)
            self.nbytes += sum(v.nbytes for v in vars(self.tables).values() if isinstance(v, np.ndarray))

    def rows(self, x: np.ndarray, y: np.ndarray) -> tuple[CellTables, np.ndarray]:
        """Tables (as arrays) holding the cells (x[i], y[i]), and each cell's row."""
        if self.tables is not None:
            return self.tables, x * self.m + y
        return self._tabulate(x, y), np.arange(len(x))

    def row(self, obs: Observation) -> tuple[CellTables, int]:
        """Tables (as lists) holding this observation's cell, and its row. A visited cell's rows are
        kept, whether the layout is tabulated or not (an untabulated one built them every call:
        a K = 1000 layout cost 11 ms a decision, a review found)."""
        x, y = obs.position
        r = x * self.m + y
        found = self._cell_lists.get(r)
        if found is None:
            tables, at = (self.tables, r) if self.tables is not None else (self._tabulate(np.array([x]), np.array([y])), 0)
            if self._per_relay is None:
                self._per_relay = {name: getattr(tables, name).tolist() for name in PER_RELAY}
            found = tables.cell_lists(at, self._per_relay)
            _cache.remember(self, self._cell_lists, r, found, self._cell_bytes)
        return found, 0

    def _tabulate(self, cell_x: np.ndarray, cell_y: np.ndarray) -> CellTables:
        return tabulate(self.m, self.relay_x, self.relay_y, self.spots, self.radius, cell_x, cell_y, self._relay_back)


# The previous call's (relay x list, relay y list, safe spots, grid size, range, layout): the
# simulator hands the same lists to every observation of a run, so identity finds the layout
# without building the key. One tuple, read once: safe if another thread replaces it meanwhile.
_last: list = [(None, None, None, None, None, None)]


def _dropped(lay: Layout) -> None:
    if _last[0][5] is lay:
        _last[0] = (None,) * 6


_cache = LayoutCache(CACHE_BUDGET_BYTES, _dropped)


def layout_key(obs: Observation) -> tuple:
    """What the encoder tables are cached by (``Layout(*key)`` builds them; the service bounds a
    request's distinct keys, ``service.limits``)."""
    rel = obs.relays
    return obs.grid_size, tuple(rel.x), tuple(rel.y), tuple(map(tuple, obs.safe_spots)), obs.range_cells


def layout_of(obs: Observation) -> Layout:
    rel = obs.relays
    last = _last[0]
    if (rel.x is last[0] and rel.y is last[1] and obs.safe_spots is last[2] and obs.grid_size == last[3]
            and obs.range_cells == last[4]):
        return last[5]
    key = layout_key(obs)
    found = _cache.get(key)
    if found is None:
        found = _cache.add(key, Layout(*key))
    _last[0] = (rel.x, rel.y, obs.safe_spots, obs.grid_size, obs.range_cells, found)
    return found


def set_cache_budget(nbytes: int) -> None:
    """Bound the bytes of cached encoder tables (per process); drops least recently used layouts."""
    _cache.set_budget(nbytes)


def cache_bytes() -> int:
    """Estimated bytes of the encoder tables cached now."""
    return _cache.nbytes


def layouts_built() -> int:
    """How many layouts were built (cache misses) in this process (``navigation.layouts_built``'s twin)."""
    return _cache.built


_ALLOWED: dict[tuple, list[bool]] = {}


def allowed_flags(obs: Observation) -> list[bool]:
    """Per move of MOVE_ORDER: is it in the observation's allowed moves (cached per move set)."""
    key = tuple(obs.allowed_moves)
    found = _ALLOWED.get(key)
    if found is None:
        if len(_ALLOWED) >= 256:
            _ALLOWED.clear()
        found = _ALLOWED[key] = [mv in key for mv in MOVE_ORDER]
    return found
