"""Grid geometry shared by the static planners: steps to reach a relay's range, safe-spot
distances, the energy guard, and the move that heads for a target.

Moves are unit steps, so the number of slots to get from a cell into the range (Euclidean radius
r, in cells) of a relay is the Manhattan distance minus the best reduction a point of the disk can
offer; that reduction only depends on the distances clipped to floor(r), so it is tabulated once.
"""

from __future__ import annotations

import math
from functools import lru_cache

from simulator.moves import MOVE_ORDER, Move
from simulator.observation import Observation

EPS = 1e-9


@lru_cache(maxsize=64)
def _reduction_table(radius: float) -> tuple[int, tuple[tuple[int, ...], ...]]:
    big = int(math.floor(radius + EPS))
    pts = [(a, b) for a in range(big + 1) for b in range(big + 1) if a * a + b * b <= radius * radius + EPS]
    table = tuple(
        tuple(max(min(a, dx) + min(b, dy) for a, b in pts) for dy in range(big + 1)) for dx in range(big + 1)
    )
    return big, table


def steps_into_range(px: int, py: int, tx: int, ty: int, radius: float) -> int:
    """Fewest unit moves from (px, py) to a cell within ``radius`` of (tx, ty)."""
    dx, dy = abs(px - tx), abs(py - ty)
    big, table = _reduction_table(radius)
    return dx + dy - table[min(dx, big)][min(dy, big)]


def nearest_safe_steps(x: int, y: int, obs: Observation) -> tuple[int, list[int]]:
    best, cell = None, None
    for s in obs.safe_spots:
        d = abs(x - s[0]) + abs(y - s[1])
        if best is None or d < best:
            best, cell = d, s
    return best, cell


def slot_energy(obs: Observation) -> float:
    """Worst-case energy of one slot, plus the energy to receive a full slot of data."""
    return max(obs.move_energy_j, obs.hover_energy_j) + obs.link_rate_bps * obs.slot_s * obs.rx_j_per_bit


def affordable(obs: Observation, slots: int) -> bool:
    """Can the node spend ``slots`` more slots and still have energy left (small margin)?"""
    return obs.energy_j - slots * slot_energy(obs) > 1e-6 * obs.battery_j


def legal_moves(obs: Observation) -> list[Move]:
    m = obs.grid_size
    x, y = obs.position
    out = []
    for mv in MOVE_ORDER:
        if mv not in obs.allowed_moves:
            continue
        dx, dy = mv.delta
        if 0 <= x + dx < m and 0 <= y + dy < m:
            out.append(mv)
    return out


def move_toward(obs: Observation, tx: int, ty: int, radius: float) -> Move:
    """The legal move whose destination is fewest steps from the target's range; among equals,
    the cheaper one (a rotary-wing UAV spends less moving than hovering), then the nearer to the
    target itself, then north, east, south, west, hover."""
    x, y = obs.position
    hover_j = obs.park_energy_j if [x, y] in obs.safe_spots else obs.hover_energy_j
    best, best_key = None, None
    for rank, mv in enumerate(legal_moves(obs)):
        dx, dy = mv.delta
        nx, ny = x + dx, y + dy
        cost = hover_j if mv is Move.hover else obs.move_energy_j
        key = (steps_into_range(nx, ny, tx, ty, radius), cost, abs(nx - tx) + abs(ny - ty), rank)
        if best_key is None or key < best_key:
            best, best_key = mv, key
    return best


def relay_in_range(obs: Observation) -> int | None:
    """Index (into the relay columns) of the relay in range holding the most data, if any."""
    x, y = obs.position
    r2 = obs.range_cells * obs.range_cells + EPS
    rel = obs.relays
    best, best_buf = None, -1.0
    for i, (rx, ry) in enumerate(zip(rel.x, rel.y)):
        if (rx - x) ** 2 + (ry - y) ** 2 <= r2 and rel.buffered_bits[i] > best_buf:
            best, best_buf = i, rel.buffered_bits[i]
    return best


def trip_slots(obs: Observation, i: int) -> tuple[int, int]:
    """Slots to reach relay i's range from here, and a bound on the slots from there to a safe spot."""
    x, y = obs.position
    rx, ry = obs.relays.x[i], obs.relays.y[i]
    there = max(1, steps_into_range(x, y, rx, ry, obs.range_cells))
    back, _ = nearest_safe_steps(rx, ry, obs)
    return there, back + int(math.floor(obs.range_cells + EPS))
