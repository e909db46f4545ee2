"""Work bounds of one request, checked after parsing and before any planner runs.

The static planners build range tables per relay layout (relays x cells of the collection disk), a
learned planner's encoder tables per layout (grid_size^2 x (relays + 1) cells; also built by
``lookahead-macro``, whose planner says so in ``encoder_tables``),
tsp solves a tour per new relay set, a planner's end game (``planners.end_game``) plays up to
5 x 100 lookahead decisions for an observation in its window, every planner is linear in relays and safe spots, and all of
it runs on the worker's event loop. A request whose work would exceed the service's settings
(service.settings, documented in docs/service.md) is refused at once with 422 naming the field
and the limit. Distinct layouts are counted by the planners' own cache keys
(``navigation.layout_key``, ``encoding_geometry.layout_key``), so a batch that varies only the safe
spots or the energies still pays for each table it would build. A non-finite number is refused
the same way (JSON has none, but the parser accepts ``NaN``,
``Infinity`` and overflowing literals such as ``1e400``).
"""

from __future__ import annotations

import math
from functools import lru_cache

from planners import navigation
from planners.dqn import encoding_geometry
from simulator.grid import disk_offsets

SCALARS = ("cell_m", "time_s", "horizon_s", "slot_s", "energy_j", "battery_j", "move_energy_j", "hover_energy_j",
           "park_energy_j", "rx_j_per_bit", "link_rate_bps", "range_cells", "recharge_below")
OPTIONAL_SCALARS = ("recharge_power_w", "energy_used_j")
COLUMNS = ("buffered_bits", "capacity_bits", "collected_bits", "last_collected_s", "last_visited_s")


class OverLimit(Exception):
    def __init__(self, loc: list, msg: str, kind: str = "less_than_equal"):
        super().__init__(msg)
        self.issue = {"loc": ["body", *loc], "msg": msg, "type": kind}


@lru_cache(maxsize=512)
def disk_cells(radius: float) -> int:
    return len(disk_offsets(radius))


def _finite(obs, where: list) -> None:
    for name in SCALARS:
        if not math.isfinite(getattr(obs, name)):
            raise OverLimit([*where, name], f"{name}: must be a finite number", "finite_number")
    for name in OPTIONAL_SCALARS:
        v = getattr(obs, name)
        if v is not None and not math.isfinite(v):
            raise OverLimit([*where, name], f"{name}: must be a finite number or null", "finite_number")
    rel = obs.relays
    for name in COLUMNS:
        col = getattr(rel, name)
        values = col if name.endswith("bits") else [v for v in col if v is not None]
        if not math.isfinite(sum(values)):  # a sum of finite numbers may still overflow: look closer
            for i, v in enumerate(col):
                if v is not None and not math.isfinite(v):
                    raise OverLimit([*where, "relays", name, i], f"relays.{name}[{i}]: must be a finite number",
                                    "finite_number")


def _one(obs, s, planner: str, where: list, encoder_tables: bool = False) -> int:
    """Check one observation; returns its layout cells."""
    _finite(obs, where)
    if obs.grid_size > s.max_grid_size:
        raise OverLimit([*where, "grid_size"], f"grid_size {obs.grid_size} is over this service's limit of "
                        f"{s.max_grid_size}")
    k = len(obs.relays.id)
    if k > s.max_relays:
        raise OverLimit([*where, "relays", "id"], f"{k} relays; this service takes at most {s.max_relays}", "too_long")
    if len(obs.safe_spots) > s.max_safe_spots:
        raise OverLimit([*where, "safe_spots"], f"{len(obs.safe_spots)} safe spots; this service takes at most "
                        f"{s.max_safe_spots}", "too_long")
    if obs.range_cells > s.max_range_cells:
        raise OverLimit([*where, "range_cells"], f"range_cells {obs.range_cells!r} is over this service's limit "
                        f"of {s.max_range_cells:g} cells")
    if planner == "tsp" and k > s.max_tsp_relays:
        raise OverLimit([*where, "relays", "id"], f"{k} relays; this service solves tsp tours over at most "
                        f"{s.max_tsp_relays} relays", "too_long")
    if encoder_tables and obs.grid_size * obs.grid_size * (k + 1) > s.max_learned_table_cells:
        raise OverLimit([*where, "grid_size"], f"grid_size {obs.grid_size} squared x ({k} relays + 1) is over this "
                        f"service's limit of {s.max_learned_table_cells} cells for a learned planner's encoder "
                        f"(which {planner!r} uses)")
    cells = k * disk_cells(obs.range_cells)
    if cells > s.max_layout_cells:
        raise OverLimit([*where, "range_cells"], f"{k} relays x {disk_cells(obs.range_cells)} cells in range "
                        f"({cells}) is over this service's limit of {s.max_layout_cells} layout cells")
    return cells


def check(observations, s, planner: str, where, encoder_tables: bool = False, costly: bool = False,
          end_game=None) -> dict | None:
    """None, or the 422 issue of the first limit the request exceeds. ``where(i)`` is the location
    of observation i in the body; ``end_game``: the planner's ``planners.end_game.EndGame``, if any."""
    try:  # (one observation too: a lowered points or table limit binds a single request as well)
        layouts: dict[tuple, int] = {}
        tables: dict[tuple, int] = {}
        tours: set[tuple] = set()
        points = end_games = 0
        most = s.points_limit(planner, costly)
        for i, obs in enumerate(observations):
            cells = _one(obs, s, planner, list(where(i)), encoder_tables)
            rel = obs.relays
            points += len(rel.id) + len(obs.safe_spots)
            if points > most:
                over = f" over the first {i + 1} observations" if i else ""
                raise OverLimit(list(where(i)), f"{points} relays and safe spots{over}; this service takes at most "
                                f"{most} per request for {planner!r}", "too_long")
            key = navigation.layout_key(obs)  # the planners' own cache keys: each new one builds tables
            if key not in layouts:
                layouts[key] = cells
                if sum(layouts.values()) > s.max_layout_cells:
                    raise OverLimit(list(where(i)), f"{len(layouts)} distinct layouts (relays, safe spots, range, "
                                    f"grid, moves and energies) of {sum(layouts.values())} layout cells in all; this "
                                    f"service takes at most {s.max_layout_cells} per request")
            if encoder_tables:
                key = encoding_geometry.layout_key(obs)
                if key not in tables:
                    tables[key] = obs.grid_size * obs.grid_size * (len(rel.id) + 1)
                    if sum(tables.values()) > s.max_request_table_cells:
                        raise OverLimit(list(where(i)), f"{len(tables)} distinct encoder layouts (grid, relays, safe "
                                        f"spots, range) of {sum(tables.values())} cells in all; this service builds at "
                                        f"most {s.max_request_table_cells} per request for {planner!r}")
            if end_game is not None and end_game.plays(obs):
                end_games += 1
                if end_games > s.max_end_game_observations:
                    raise OverLimit(list(where(i)), f"{end_games} observations in the end game (the last "
                                    f"{end_game.window} slots, with recharge_power_w and energy_used_j); this service "
                                    f"plays at most {s.max_end_game_observations} per request for {planner!r}",
                                    "too_long")
            if planner == "tsp":
                tours.add((tuple(rel.id), tuple(rel.x), tuple(rel.y)))
                if len(tours) > s.max_tsp_tours:
                    raise OverLimit(list(where(i)), f"{len(tours)} distinct relay sets; this service solves at "
                                    f"most {s.max_tsp_tours} tsp tours per request", "too_long")
    except OverLimit as e:
        return e.issue
    return None
