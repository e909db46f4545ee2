"""The DQN features' arithmetic, written once for one observation and for a batch.

Every function here takes ``ops`` - ``SCALAR`` (Python numbers: one observation, where a NumPy call
would cost more than the arithmetic on a handful of relays) or ``ARRAY`` (NumPy columns, one row
per observation of a batch) - and the same expression runs on both. Both follow IEEE double
arithmetic operation for operation (sines from ``math`` in both, fill sums by Python's ``sum``, sorts
stable), so for finite inputs an observation gives the same bits alone and in a batch; the encoders
round to float32 at the end.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np

DAY_S = 86400.0
EPS = 1e-9


def _where(cond, a, b):
    return a if cond else b


def _ratio_or(num, den, default):
    return num / den if den > 0 else default


def _order(primary, secondary, count: int) -> list[int]:
    return [i for _, _, i in sorted(zip(primary, secondary, range(len(primary))))[:count]]


SCALAR = SimpleNamespace(
    minimum=min,
    maximum=max,
    where=_where,
    ratio_or=_ratio_or,  # num / den where den > 0, else default
    sin=math.sin,
    cos=math.cos,
    order=_order,  # indices sorted by (primary, secondary), then index; the first ``count``
)


def _array_ratio_or(num, den, default):
    return np.divide(num, den, out=np.full(np.shape(den), default, dtype=np.float64), where=den > 0)


ARRAY = SimpleNamespace(
    minimum=np.minimum,
    maximum=np.maximum,
    where=np.where,
    ratio_or=_array_ratio_or,
    sin=lambda v: np.fromiter(map(math.sin, v.tolist()), np.float64, len(v)),  # math's, as SCALAR, on any CPU
    cos=lambda v: np.fromiter(map(math.cos, v.tolist()), np.float64, len(v)),
    order=lambda primary, secondary, count: np.lexsort((secondary, primary), axis=-1)[..., :count],
)


@dataclass
class Inputs:
    """What the global features read: Python numbers for one observation, or (n,) columns."""

    grid: Any  # grid size (int)
    x: Any
    y: Any
    energy: Any
    battery: Any
    move_j: Any
    hover_j: Any
    per_slot: Any  # worst-case energy of one slot (planners.navigation.slot_energy)
    time_s: Any
    horizon_s: Any
    hover_allowed: Any  # bool
    relays: int  # K (one layout per batch, so one number)
    fill_total: Any  # sum of the relays' fills (buffered / capacity), in column order
    fill_max: Any
    safe_steps: Any  # of the observation's cell (planners.dqn.encoding_geometry.CellTables)
    on_safe: Any
    near_x: Any
    near_y: Any


N_GLOBAL = 16


def global_features(ops, g: Inputs) -> list:
    """The 16 features every encoding starts with (the order is part of the encoding version)."""
    has_cost = g.per_slot > 0
    margin = ops.where(has_cost, ops.ratio_or(g.energy, g.per_slot, 0.0) - g.safe_steps, 1e6)
    battery_slots = ops.ratio_or(g.battery, g.per_slot, 1e6)
    tod = 2 * math.pi * (g.time_s % DAY_S) / DAY_S
    remaining_h = ops.maximum(0.0, g.horizon_s - g.time_s) / 3600.0
    k = g.relays
    return [
        g.energy / g.battery,  # battery fraction
        ops.minimum(1.0, ops.maximum(-1.0, margin / battery_slots)),  # spare slots after a safe spot, in batteries
        g.on_safe,
        (g.near_x - g.x) / g.grid,  # offset to the nearest safe spot
        (g.near_y - g.y) / g.grid,
        ops.minimum(1.0, g.safe_steps * g.move_j / g.battery * 4),  # and the energy to get there
        ops.sin(tod),  # time of day
        ops.cos(tod),
        ops.minimum(1.0, remaining_h / 4.0),  # time left to the horizon, two scales
        ops.minimum(1.0, remaining_h / 0.5),
        g.hover_allowed,
        min(1.0, k / 10.0),  # relay count
        g.fill_total / k if k else 0.0,  # mean, max and total fill
        g.fill_max if k else 0.0,
        g.fill_total / 10.0,
        ops.minimum(1.0, g.hover_j / ops.maximum(g.move_j, EPS) / 2),  # hover-to-move energy ratio
    ]


def inflow(ops, buffered, capacity, since_s, slot_s) -> tuple:
    """A relay's recent inflow in buffer-fulls per hour, and the hours until its buffer is full.

    After a collection the buffer starts again from (nearly) empty, so buffered / time since the
    last collection (never collected: since the start) is the inflow; no history needed."""
    rate = buffered / ops.maximum(since_s, slot_s)
    fills_per_h = rate * 3600.0 / capacity
    hours_to_full = ops.where(rate > 0, (capacity - buffered) / ops.maximum(rate, EPS) / 3600.0, 24.0)
    return fills_per_h, hours_to_full


def move_open(allowed, in_grid, parks, back, energy, per_slot, battery):
    """The move mask: allowed, on the grid, and a safe spot stays reachable with the energy left
    (landing on a safe spot needs one slot's energy; parking is always safe)."""
    lands_home = (back == 0) & (energy > per_slot * (1 + 1e-6))
    return allowed & in_grid & (parks | lands_home | (energy - (1 + back) * per_slot > 1e-6 * battery))


MOVE_FEATURES = 4  # per move: open, lands on a safe spot, parks, steps to a safe spot after / grid
RELAY_FEATURES = 10  # per relay slot: the 6 below, then the change in steps of each of the 4 moves


def relay_slot_features(ops, fill, buffered, capacity, since_s, slot_s, steps, grid) -> tuple:
    """A relay slot of the ``moves`` encoding, without the per-move step changes: ``steps`` into its
    range, ``since_s`` since its last collection (see inflow)."""
    fills_per_h, hours_to_full = inflow(ops, buffered, capacity, since_s, slot_s)
    return (1.0, fill, ops.minimum(1.0, fills_per_h / 2), ops.minimum(1.0, hours_to_full / 4), steps / grid,
            steps == 0)


def candidate_open(buffered, there, back, energy, per_slot, battery):
    """Has data, and the energy covers getting there, back to a safe spot, and two spare slots
    (one to collect, one of slack for receive energy)."""
    return (buffered > 0) & (energy - (there + back + 2) * per_slot > 1e-6 * battery)


CANDIDATE_FEATURES = 14


def candidate_features(ops, is_open, fill, buffered, capacity, since_s, slot_s, there, back, dx, dy, grid, move_j,
                       battery) -> tuple:
    """A candidate of the ``targets`` encoding: ``there`` slots into its range, ``back`` (bound)
    from there to a safe spot, (dx, dy) its offset in cells, ``since_s`` see inflow."""
    fills_per_h, hours_to_full = inflow(ops, buffered, capacity, since_s, slot_s)
    slot_h = slot_s / 3600.0
    slack = hours_to_full - there * slot_h  # hours between arriving and overflowing (< 0: drops)
    return (
        1.0,
        is_open,
        fill,
        ops.minimum(1.5, fill + fills_per_h * there * slot_h),  # fill on arrival
        ops.minimum(1.0, fills_per_h / 2),
        ops.minimum(1.0, hours_to_full / 4),
        ops.minimum(1.0, there * move_j / battery * 4),
        ops.minimum(1.0, there * slot_h * 2),
        ops.minimum(1.0, back * move_j / battery * 4),
        there == 0,
        dx / grid,
        dy / grid,
        ops.minimum(1.0, ops.maximum(-1.0, slack)),
        ops.minimum(1.0, ops.maximum(-1.0, slack * 4)),
    )
