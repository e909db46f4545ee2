"""Grid geometry shared by the static planners: steps to reach a relay's range, safe-spot
distances, the energy guard, and the move that heads for a target.

Moves are unit steps, so the number of slots to get from a cell into the range (Euclidean radius
r, in cells) of a relay is the Manhattan distance minus the best reduction a point of the disk can
offer; that reduction only depends on the distances clipped to floor(r), so it is tabulated once.
Geometry derived from the relay layout is cached per layout: planners stay stateless (the cache
is a pure function of the observation) and cheap enough to be asked every slot. With many relays
(``VECTOR_MIN_RELAYS``) the per-relay trip lengths are computed in NumPy instead of per cell in
Python: the same integers, so the same decisions.

Reading fields: a pydantic model's attribute costs ~80 ns on CPython 3.11, a look-up in its
``__dict__`` (where pydantic keeps the fields) ~20 ns: ``BaseModel`` defines ``__getattr__``, and
the interpreter does not specialise attribute loads on such classes. The per-slot paths the
simulator runs (``layout``, greedy's decision) read an observation's ``__dict__`` once and its
fields from there; everything else reads attributes.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from planners.layout_cache import LayoutCache
from simulator.grid import disk_offsets
from simulator.moves import MOVE_ORDER, Move
from simulator.observation import Decision, Observation, trusted

EPS = 1e-9
VECTOR_MIN_RELAYS = 64  # from this many relays, per-relay scans run on NumPy arrays


@lru_cache(maxsize=64)
def reduction_table(radius: float) -> tuple[int, tuple[tuple[int, ...], ...]]:
    """For offsets (dx, dy) clipped to floor(r): how many of the dx + dy unit moves towards a cell
    the link range saves (the most min(a, dx) + min(b, dy) over the disk's points a^2 + b^2 <= r^2)."""
    return _reduction_table(int(math.floor(radius + EPS)), int(math.floor(radius * radius + EPS)))


@lru_cache(maxsize=512)
def _reduction_table(big: int, r2: int) -> tuple[int, tuple[tuple[int, ...], ...]]:
    # A table depends on the radius only through these two integers, so clients sending many
    # nearly equal radii share it (256 radii near 20 built 256 tables in 7-8 s, a review found).
    a, b = (v.ravel() for v in np.mgrid[0 : big + 1, 0 : big + 1])
    inside = a * a + b * b <= r2
    a, b, steps = a[inside], b[inside], np.arange(big + 1)
    saved = np.minimum(a[:, None], steps)[:, :, None] + np.minimum(b[:, None], steps)[:, None, :]
    table = saved.max(axis=0)  # [dx, dy]
    return big, tuple(tuple(int(v) for v in row) for row in table)


@lru_cache(maxsize=64)
def reduction_array(radius: float) -> tuple[int, np.ndarray]:
    """``reduction_table`` as an array, indexed [min(dx, big), min(dy, big)]."""
    big, table = reduction_table(radius)
    return big, np.asarray(table, dtype=np.int64)


def steps_into_range(px: int, py: int, tx: int, ty: int, radius: float) -> int:
    """Fewest unit moves from (px, py) to a cell within ``radius`` of (tx, ty)."""
    dx, dy = abs(px - tx), abs(py - ty)
    big, table = reduction_table(radius)
    return dx + dy - table[dx if dx < big else big][dy if dy < big else big]


def nearest_safe_steps(x: int, y: int, obs: Observation) -> tuple[int, list[int]]:
    best, cell = None, None
    for s in obs.safe_spots:
        d = abs(x - s[0]) + abs(y - s[1])
        if best is None or d < best:
            best, cell = d, s
    return best, cell


# Estimated bytes of the cached geometry (measured with tracemalloc on CPython 3.11): one in-range
# cell, one more relay in a cell's list, one memoised heading, one cell's trip lengths (per relay
# and in all), one (x, y, relay) key of the relay headings (the Decision is shared); the LRU below
# bounds their sum.
CELL_BYTES, INDEX_BYTES, HEADING_BYTES, LAYOUT_BYTES = 240, 8, 460, 1024
RELAY_HEADING_BYTES = 160
TRIP_RELAY_BYTES, TRIP_BYTES = 112, 600  # (a cell's four lists: four slots, a float and two ints a relay)
CACHE_BUDGET_BYTES = 64 * 2**20


class Layout:
    """What the static planners derive from a relay layout, safe spots and range."""

    def __init__(self, obs: Observation):
        rel = obs.relays
        # Slots from anywhere in a relay's range to a safe spot are at most the relay's own
        # distance plus the largest Manhattan offset inside the disk (2 for a radius of 1.5).
        disk = disk_offsets(obs.range_cells)
        reach = max(abs(dx) + abs(dy) for dx, dy in disk)
        self.back = [nearest_safe_steps(x, y, obs)[0] + reach for x, y in zip(rel.x, rel.y)]
        self.heading: dict[tuple, Decision] = {}  # (x, y, tx, ty, radius, kind) -> Decision
        self.relay_heading: dict[tuple[int, int, int], Decision] = {}  # (x, y, relay index) -> Decision
        self.trips: dict[tuple[int, int], tuple[list, list, list, list]] = {}  # cell -> trips_from_cell's lists
        self.cached = False  # in the layout cache (LayoutCache sets it)
        self.fewest = collect_slots(obs)
        self.slot_energy = slot_energy(obs)  # its constants are part of the layout's key
        self.radius = obs.range_cells
        self.x, self.y = rel.x, rel.y
        self.arrays = tuple(np.asarray(v, dtype=np.int64) for v in (rel.x, rel.y, self.back))  # for trip_arrays
        self.in_range: dict[tuple[int, int], list[int]] = {}
        for i, (x, y) in enumerate(zip(rel.x, rel.y)):
            for dx, dy in disk:
                self.in_range.setdefault((x + dx, y + dy), []).append(i)
        self.nbytes = (LAYOUT_BYTES + 64 * len(self.back) + CELL_BYTES * len(self.in_range)
                       + INDEX_BYTES * (len(rel.x) * len(disk) - len(self.in_range)))


_last: list = [None] * 5  # (x list, y list, safe list, Layout, moves list) of the previous call


def _dropped(lay: Layout) -> None:
    if _last[3] is lay:
        _last[:] = [None] * 5


_cache = LayoutCache(CACHE_BUDGET_BYTES, _dropped)


def set_cache_budget(nbytes: int) -> None:
    """Bound the bytes of cached layout geometry (per process); drops least recently used layouts."""
    _cache.set_budget(nbytes)


def cache_bytes() -> int:
    """Estimated bytes of the layout geometry cached now."""
    return _cache.nbytes


def layouts_built() -> int:
    """How many layouts were built (cache misses) in this process: a server can tell when its
    long-lived heap grew (e.g. to move the new tables out of the garbage collector's way)."""
    return _cache.built


def layout(obs: Observation) -> Layout:
    """The cached Layout of the observation's relays, safe spots, moves and constants. The last one
    is returned at once for an observation holding the very same lists and range (the simulator's,
    slot after slot); a copy of an observation with other energies, rates or grid but the same lists
    (``model_copy(update=...)``) is not told apart: build it with new lists."""
    fields = obs.__dict__  # (the module's note on reading fields)
    return layout_of_fields(obs, fields, fields["relays"].__dict__)


def layout_key(obs: Observation) -> tuple:
    """What a Layout is cached by: an observation with another key gets tables of its own (the
    service bounds a request's distinct keys, ``service.limits``)."""
    rel = obs.relays
    return (
        tuple(rel.x), tuple(rel.y), tuple(map(tuple, obs.safe_spots)), obs.range_cells, obs.grid_size,
        tuple(obs.allowed_moves), obs.move_energy_j, obs.hover_energy_j, obs.park_energy_j,
        obs.link_rate_bps, obs.slot_s, obs.rx_j_per_bit,
    )


def layout_of_fields(obs: Observation, fields: dict, relay_fields: dict) -> Layout:
    """``layout``, given the observation's ``__dict__`` and its relays'."""
    if (relay_fields["x"] is _last[0] and relay_fields["y"] is _last[1] and fields["safe_spots"] is _last[2]
            and fields["allowed_moves"] is _last[4] and fields["range_cells"] == _last[3].radius):
        return _last[3]
    rel = obs.relays
    key = layout_key(obs)
    found = _cache.get(key)
    if found is None:
        found = _cache.add(key, Layout(obs))
    _last[:] = [rel.x, rel.y, obs.safe_spots, found, obs.allowed_moves]
    return found


def slot_energy(obs: Observation) -> float:
    """Worst-case energy of one slot, plus the energy to receive a full slot of data."""
    return max(obs.move_energy_j, obs.hover_energy_j) + obs.link_rate_bps * obs.slot_s * obs.rx_j_per_bit


def affordable(obs: Observation, slots: int, per_slot: float | None = None) -> bool:
    """Can the node spend ``slots`` more slots and still have energy left (small margin)?
    ``per_slot``: ``slot_energy(obs)`` if the caller has it (a Layout's ``slot_energy``)."""
    return spares_energy(obs.energy_j, obs.battery_j, slots, slot_energy(obs) if per_slot is None else per_slot)


def spares_energy(energy_j: float, battery_j: float, slots: int, per_slot: float) -> bool:
    """``affordable`` on the observation's energy and battery (read by the caller)."""
    return energy_j - slots * per_slot > 1e-6 * battery_j


_move_table_cache: list = [None, ()]


def _move_table(obs: Observation) -> tuple[tuple[int, Move, int, int], ...]:
    """(rank, move, dx, dy) of the allowed moves, in MOVE_ORDER (cached per moves list)."""
    allowed = obs.allowed_moves
    if allowed is not _move_table_cache[0]:
        table = tuple((r, mv, *mv.delta) for r, mv in enumerate(MOVE_ORDER) if mv in allowed)
        _move_table_cache[:] = [allowed, table]
    return _move_table_cache[1]


def legal_moves(obs: Observation) -> list[Move]:
    m = obs.grid_size
    x, y = obs.position
    return [mv for _, mv, dx, dy in _move_table(obs) if 0 <= x + dx < m and 0 <= y + dy < m]


def move_toward(obs: Observation, tx: int, ty: int, radius: float) -> Move:
    """The legal move whose destination is fewest steps from the target's range; among equals,
    the cheaper one (a rotary-wing UAV spends less moving than hovering), then the nearer to the
    target itself, then north, east, south, west, hover."""
    x, y = obs.position
    m = obs.grid_size
    hover_j = obs.park_energy_j if [x, y] in obs.safe_spots else obs.hover_energy_j
    move_j = obs.move_energy_j
    big, table = reduction_table(radius)
    best, best_key = None, None
    for rank, mv, ddx, ddy in _move_table(obs):
        nx, ny = x + ddx, y + ddy
        if not (0 <= nx < m and 0 <= ny < m):
            continue
        dx, dy = abs(nx - tx), abs(ny - ty)
        key = (dx + dy - table[dx if dx < big else big][dy if dy < big else big], move_j if ddx or ddy else hover_j, dx + dy, rank)
        if best_key is None or key < best_key:
            best, best_key = mv, key
    return best


def relay_in_range(obs: Observation, geo: Layout | None = None) -> int | None:
    """Index (into the relay columns) of the relay in range holding the most data, if any
    (ties: the first), as the simulator serves it."""
    position = obs.position
    return serving_relay(geo or layout(obs), (position[0], position[1]), obs.relays.buffered_bits)


def serving_relay(geo: Layout, cell: tuple[int, int], buffered: list[float]) -> int | None:
    """``relay_in_range`` from the node's cell and the relays' buffered bits."""
    near = geo.in_range.get(cell)
    if near is None:
        return None
    best = near[0]
    for i in near:
        if buffered[i] > buffered[best] or (buffered[i] == buffered[best] and i < best):
            best = i
    return best


def collect_slots(obs: Observation) -> int:
    """The fewest slots one more collection takes: one, or two without hover (off the relay and back)."""
    return 1 if "hover" in obs.allowed_moves else 2


def trip_slots(obs: Observation, i: int) -> tuple[int, int]:
    """Slots to reach relay i's range from here, and a bound on the slots from there to a safe spot."""
    x, y = obs.position
    there = max(collect_slots(obs), steps_into_range(x, y, obs.relays.x[i], obs.relays.y[i], obs.range_cells))
    return there, layout(obs).back[i]


def decision(move: Move, target: list[int] | None = None, kind: str | None = None) -> Decision:
    """A Decision from values a planner computed (already valid by construction)."""
    return trusted(Decision, {"move": move, "target": target, "target_kind": kind})


def heading_to(obs: Observation, tx: int, ty: int, radius: float, kind: str, geo: Layout | None = None) -> Decision:
    """The Decision that moves toward (tx, ty) (see move_toward), memoised per layout: it only
    depends on the cell, the target and the layout's constants. Treat it as read-only."""
    x, y = obs.position
    geo = geo or layout(obs)
    key = (x, y, tx, ty, radius, kind)
    found = geo.heading.get(key)
    if found is None:
        found = decision(move_toward(obs, tx, ty, radius), [tx, ty], kind)
        _cache.remember(geo, geo.heading, key, found, HEADING_BYTES)
    return found


def trips_from(obs: Observation, geo: Layout | None = None) -> tuple[list[int], list[int]]:
    """Per relay (column order), from the node's cell: the steps into its range
    (``steps_into_range``), and the slots of a trip there (at least ``collect_slots``) plus a bound
    on those on to a safe spot (``Layout.back``). Lists memoised per cell of the layout."""
    position = obs.position
    return trips_from_cell(geo or layout(obs), (position[0], position[1]))[:2]


def trips_from_cell(geo: Layout, cell: tuple[int, int]) -> tuple[list[int], list[int], list[int], list[float]]:
    """``trips_from`` the given cell, and two lists more per relay: the slots of the way into its
    range counted as at least one, and the trip's ``need`` times the layout's ``slot_energy``."""
    found = geo.trips.get(cell)
    if found is None:
        x, y = cell
        big, table = reduction_table(geo.radius)
        steps = []
        for rx, ry in zip(geo.x, geo.y):
            dx, dy = abs(x - rx), abs(y - ry)
            steps.append(dx + dy - table[dx if dx < big else big][dy if dy < big else big])
        fewest = geo.fewest
        need = [(s if s > fewest else fewest) + b for s, b in zip(steps, geo.back)]
        per_slot = geo.slot_energy
        found = (steps, need, [s if s > 1 else 1 for s in steps], [n * per_slot for n in need])
        _cache.remember(geo, geo.trips, cell, found, TRIP_BYTES + TRIP_RELAY_BYTES * len(steps))
    return found


def trip_arrays(obs: Observation, geo: Layout | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``trips_from`` as int64 arrays, computed in NumPy (for many relays: nothing is memoised
    per cell)."""
    geo = geo or layout(obs)
    xs, ys, back = geo.arrays
    big, table = reduction_array(geo.radius)
    dx, dy = np.abs(xs - obs.position[0]), np.abs(ys - obs.position[1])
    steps = dx + dy - table[np.minimum(dx, big), np.minimum(dy, big)]
    return steps, np.maximum(steps, geo.fewest) + back


def head_for_relay(obs: Observation, i: int, geo: Layout | None = None) -> Decision:
    """``heading_to`` relay i's range, memoised per cell and relay as well."""
    position = obs.position
    return heading_for_relay(geo or layout(obs), obs, (position[0], position[1]), i)


def heading_for_relay(geo: Layout, obs: Observation, cell: tuple[int, int], i: int) -> Decision:
    """``head_for_relay`` from the node's cell."""
    key = (*cell, i)
    found = geo.relay_heading.get(key)
    if found is None:
        found = heading_to(obs, geo.x[i], geo.y[i], geo.radius, "relay", geo)
        _cache.remember(geo, geo.relay_heading, key, found, RELAY_HEADING_BYTES)
    return found
