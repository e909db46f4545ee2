"""Observation -> network input, computed from the Observation contract only.

The env, the in-process planners and the HTTP service all call these functions, so a model sees
the same numbers wherever it runs. Every feature is relative or normalised (cells divided by the
grid size, energy by the battery, data by the buffer capacity, time in hours or as time of day),
and relays fill a fixed number of slots with a presence flag, so one model runs on any K and any
grid. Bump the version whenever a feature changes meaning: checkpoints record it and refuse to load
under another; ``tests/data/encoding_golden.npz`` holds the current numbers, bit for bit.

Two encodings:

* ``moves``   - for the paper's four-move DQN (plus hover): per-move safety and per-relay
  "does this move bring me closer" features; the action is a Move.
* ``targets`` - for the target-picking DQN: action 0 parks at the nearest safe spot, action j >= 1
  heads for the j-th candidate relay (the fullest ones, up to ``CANDIDATES``).

How: the geometry of the observation's cell is looked up in per-layout tables
(``encoding_geometry``); the arithmetic is written once (``encoding_features``) and run on Python
numbers for one observation (``encode_moves``, ``encode_targets``, ``move_mask``: planners call
them every decision, where NumPy's per-call overhead would cost more than the work) or on NumPy
columns for a batch (``encode_*_batch``: one row per observation, one layout at a time).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from planners.dqn.encoding_features import (
    ARRAY,
    CANDIDATE_FEATURES,
    DAY_S,
    EPS,
    MOVE_FEATURES,
    N_GLOBAL,
    RELAY_FEATURES,
    SCALAR,
    Inputs,
    candidate_features,
    candidate_open,
    global_features,
    move_open,
    relay_slot_features,
)
from planners.dqn.encoding_geometry import CellTables, Layout, allowed_flags, layout_of
from planners.navigation import move_toward, slot_energy
from simulator.moves import MOVE_ORDER, Move
from simulator.observation import Observation

__all__ = [
    "CANDIDATES", "CANDIDATE_FEATURES", "DAY_S", "EPS", "MOVES_DIM", "MOVES_VERSION", "MOVE_FEATURES",
    "N_GLOBAL", "N_MOVES", "N_TARGET_ACTIONS", "PARK", "RELAY_FEATURES", "RELAY_SLOTS", "TARGETS_DIM",
    "TARGETS_VERSION", "candidates", "encode_moves", "encode_moves_batch", "encode_targets",
    "encode_targets_batch", "move_mask",
]

MOVES_VERSION = "moves-v1"
TARGETS_VERSION = "targets-v2"
RELAY_SLOTS = 8  # relays in the moves encoding: the nearest (fewest steps into range)
CANDIDATES = 8  # relays in the targets encoding: the fullest
N_MOVES = len(MOVE_ORDER)
MOVES_DIM = N_GLOBAL + N_MOVES * MOVE_FEATURES + RELAY_SLOTS * RELAY_FEATURES
TARGETS_DIM = N_GLOBAL + CANDIDATES * CANDIDATE_FEATURES
N_TARGET_ACTIONS = 1 + CANDIDATES
PARK = 0
HOVER = MOVE_ORDER.index(Move.hover)


# --- one observation: Python numbers ------------------------------------------------------------


def _fills(obs: Observation) -> list[float]:
    rel = obs.relays
    return [u / v for u, v in zip(rel.buffered_bits, rel.capacity_bits)]


def _inputs(obs: Observation, t: CellTables, row: int, fill: list[float], per_slot: float,
            allowed: list[bool]) -> Inputs:
    x, y = obs.position
    return Inputs(
        grid=t.grid_size, x=x, y=y, energy=obs.energy_j, battery=obs.battery_j, move_j=obs.move_energy_j,
        hover_j=obs.hover_energy_j, per_slot=per_slot, time_s=obs.time_s, horizon_s=obs.horizon_s,
        hover_allowed=allowed[HOVER], relays=len(fill), fill_total=sum(fill),
        fill_max=max(fill) if fill else 0.0, safe_steps=t.safe_steps[row], on_safe=t.on_safe[row],
        near_x=t.near_x[row], near_y=t.near_y[row],
    )


def _since_s(obs: Observation, i: int) -> float:
    """Seconds since relay i's last collection (never collected: since the start)."""
    last = obs.relays.last_collected_s[i]
    return obs.time_s - last if last is not None else obs.time_s


def _mask(obs: Observation, t: CellTables, row: int, per_slot: float, allowed: list[bool]) -> list[bool]:
    energy, battery = obs.energy_j, obs.battery_j
    per_move = zip(allowed, t.move_in_grid[row], t.move_parks[row], t.move_back[row])
    mask = [move_open(is_allowed, in_grid, parks, back, energy, per_slot, battery)
            for is_allowed, in_grid, parks, back in per_move]
    if not any(mask):  # cannot happen from a reachable state; a foreign observation may be anything
        mask[_homing_move(obs, t, row)] = True
    return mask


def _homing_move(obs: Observation, t: CellTables, row: int) -> int:
    """The move towards the nearest safe spot (left open when the energy guard closes every move)."""
    return MOVE_ORDER.index(move_toward(obs, int(t.near_x[row]), int(t.near_y[row]), 0.0))


def encode_moves(obs: Observation) -> tuple[np.ndarray, np.ndarray]:
    """Features (MOVES_DIM,) and the move mask (N_MOVES,) of one observation."""
    t, row = layout_of(obs).row(obs)
    per_slot, allowed, fill = slot_energy(obs), allowed_flags(obs), _fills(obs)
    mask = _mask(obs, t, row, per_slot, allowed)
    values = global_features(SCALAR, _inputs(obs, t, row, fill, per_slot, allowed))
    for is_open, geometry in zip(mask, t.move_geometry[row]):
        values.append(is_open)
        values += geometry
    if fill:
        buffered, capacity = obs.relays.buffered_bits, obs.relays.capacity_bits
        steps, change, slot_s, m = t.relay_steps[row], t.step_change[row], obs.slot_s, t.grid_size
        for i in SCALAR.order(steps, [-f for f in fill], RELAY_SLOTS):
            values += relay_slot_features(SCALAR, fill[i], buffered[i], capacity[i], _since_s(obs, i), slot_s,
                                          steps[i], m)
            values += change[i]
    out = np.zeros(MOVES_DIM, dtype=np.float32)
    out[: len(values)] = values
    return out, np.array(mask)


def move_mask(obs: Observation) -> np.ndarray:
    """Moves that stay on the grid, are allowed, and leave a safe spot reachable with the energy left.

    A move into a safe spot, and parking (hover on a safe spot), are always safe. If nothing passes
    (cannot happen from a reachable state, but a foreign observation may be anything), the move
    towards the nearest safe spot is left open so the planner always has an answer.
    """
    t, row = layout_of(obs).row(obs)
    return np.array(_mask(obs, t, row, slot_energy(obs), allowed_flags(obs)))


def _candidate_order(fill: list[float], t: CellTables, row: int) -> list[int]:
    return SCALAR.order([-f for f in fill], t.relay_dist[row], CANDIDATES)


def candidates(obs: Observation) -> np.ndarray:
    """Column indices of the candidate relays, fullest first (ties: nearer, then column order)."""
    t, row = layout_of(obs).row(obs)
    return np.array(_candidate_order(_fills(obs), t, row), dtype=np.int64)


def encode_targets(obs: Observation, order: Sequence[int] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Features, action mask (park + one per candidate) and the candidates' relay column indices:
    the fullest relays, or the first ``CANDIDATES`` of ``order`` (relay column indices) if given."""
    t, row = layout_of(obs).row(obs)
    per_slot, fill = slot_energy(obs), _fills(obs)
    g = _inputs(obs, t, row, fill, per_slot, allowed_flags(obs))
    values = global_features(SCALAR, g)
    mask = np.zeros(N_TARGET_ACTIONS, dtype=bool)
    mask[PARK] = True
    cand = _candidate_order(fill, t, row) if order is None else [int(i) for i in order[:CANDIDATES]]
    rel = obs.relays
    steps, buffered, capacity, slot_s = t.relay_steps[row], rel.buffered_bits, rel.capacity_bits, obs.slot_s
    for j, i in enumerate(cand):
        there, back = steps[i], t.relay_back[i]
        is_open = mask[1 + j] = candidate_open(buffered[i], there, back, g.energy, per_slot, g.battery)
        values += candidate_features(SCALAR, is_open, fill[i], buffered[i], capacity[i], _since_s(obs, i), slot_s,
                                     there, back, t.relay_x[i] - g.x, t.relay_y[i] - g.y, g.grid, g.move_j, g.battery)
    out = np.zeros(TARGETS_DIM, dtype=np.float32)
    out[: len(values)] = values
    return out, mask, np.array(cand, dtype=np.int64)


# --- a batch: NumPy columns, one row per observation, one layout at a time -----------------------


class _Rows:
    """The observations of a batch that share one layout, as columns."""

    def __init__(self, lay: Layout, observations: Sequence[Observation]):
        self.observations = observations
        self.n = n = len(observations)
        self.row_index = np.arange(n)[:, None]
        x, y = np.array([o.position for o in observations], dtype=np.int64).reshape(n, 2).T
        t, rows = self.tables, self.rows = lay.rows(x, y)
        cols = np.array(
            [(o.energy_j, o.battery_j, o.move_energy_j, o.hover_energy_j, o.slot_s, o.link_rate_bps,
              o.rx_j_per_bit, o.time_s, o.horizon_s) for o in observations], dtype=np.float64,
        ).reshape(n, 9).T
        energy, battery, move_j, hover_j, self.slot_s, link, rx_j, time_s, horizon_s = cols
        self.allowed = np.array([allowed_flags(o) for o in observations], dtype=bool).reshape(n, N_MOVES)
        k = len(t.relay_x)
        buffered = np.array([o.relays.buffered_bits for o in observations], dtype=np.float64).reshape(n, k)
        capacity = np.array([o.relays.capacity_bits for o in observations], dtype=np.float64).reshape(n, k)
        last = np.array([o.relays.last_collected_s for o in observations], dtype=np.float64).reshape(n, k)
        now = time_s[:, None]
        since = np.where(np.isnan(last), now, now - last)  # never collected (None): since the start
        self.buffered, self.capacity, self.since_s, self.fill = buffered, capacity, since, buffered / capacity
        self.inputs = Inputs(
            grid=t.grid_size, x=x, y=y, energy=energy, battery=battery, move_j=move_j, hover_j=hover_j,
            per_slot=np.maximum(move_j, hover_j) + link * self.slot_s * rx_j,  # = slot_energy
            time_s=time_s, horizon_s=horizon_s, hover_allowed=self.allowed[:, HOVER], relays=k,
            fill_total=np.array([sum(r) for r in self.fill.tolist()]),  # Python's sum, as for one
            fill_max=self.fill.max(axis=1) if k else 0.0,
            safe_steps=t.safe_steps[rows], on_safe=t.on_safe[rows], near_x=t.near_x[rows], near_y=t.near_y[rows],
        )

    def take(self, columns: np.ndarray, index: np.ndarray) -> np.ndarray:
        """Row i's columns index[i]: (n, K) and (n, slots) -> (n, slots)."""
        return columns[self.row_index, index]

    def global_features(self, width: int) -> np.ndarray:
        out = np.zeros((self.n, width), dtype=np.float32)
        for j, column in enumerate(global_features(ARRAY, self.inputs)):
            out[:, j] = column
        return out

    def move_mask(self) -> np.ndarray:
        t, rows, g = self.tables, self.rows, self.inputs
        e, ps, b = g.energy[:, None], g.per_slot[:, None], g.battery[:, None]
        mask = move_open(self.allowed, t.move_in_grid[rows], t.move_parks[rows], t.move_back[rows], e, ps, b)
        for i in np.flatnonzero(~mask.any(axis=1)):  # as _mask
            mask[i, _homing_move(self.observations[i], t, int(rows[i]))] = True
        return mask


def _fill_block(out: np.ndarray, start: int, features: tuple) -> None:
    """Write per-slot feature columns (each (n, slots) or a number) from ``start``, slot after slot."""
    n, slots = out.shape[0], next(np.shape(f)[1] for f in features if np.ndim(f) == 2)
    block = np.empty((n, slots, len(features)), dtype=np.float64)
    for j, column in enumerate(features):
        block[:, :, j] = column
    out[:, start : start + slots * len(features)] = block.reshape(n, -1)


def _moves_rows(r: _Rows) -> tuple[np.ndarray, np.ndarray]:
    """``encode_moves`` of the rows: per move, then the RELAY_SLOTS nearest relays."""
    t, rows = r.tables, r.rows
    out = r.global_features(MOVES_DIM)
    mask = r.move_mask()
    per_move = out[:, N_GLOBAL : N_GLOBAL + N_MOVES * MOVE_FEATURES].reshape(r.n, N_MOVES, MOVE_FEATURES)
    per_move[:, :, 0] = mask
    per_move[:, :, 1:] = t.move_geometry[rows]
    if r.inputs.relays:
        order = ARRAY.order(t.relay_steps[rows], -r.fill, RELAY_SLOTS)
        cells = rows[:, None]
        change = t.step_change[cells, order]  # (n, slots, 4)
        features = relay_slot_features(ARRAY, r.take(r.fill, order), r.take(r.buffered, order),
                                       r.take(r.capacity, order), r.take(r.since_s, order), r.slot_s[:, None],
                                       t.relay_steps[cells, order], t.grid_size)
        _fill_block(out, N_GLOBAL + N_MOVES * MOVE_FEATURES, features + tuple(np.moveaxis(change, -1, 0)))
    return out, mask


def _targets_rows(r: _Rows) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``encode_targets`` of the rows: the CANDIDATES fullest relays (candidates: (n, <= CANDIDATES))."""
    t, rows, g = r.tables, r.rows, r.inputs
    out = r.global_features(TARGETS_DIM)
    mask = np.zeros((r.n, N_TARGET_ACTIONS), dtype=bool)
    mask[:, PARK] = True
    cand = ARRAY.order(-r.fill, t.relay_dist[rows], CANDIDATES)
    if not g.relays:
        return out, mask, cand
    there, back, buffered = t.relay_steps[rows[:, None], cand], t.relay_back[cand], r.take(r.buffered, cand)
    energy, per_slot, battery = g.energy[:, None], g.per_slot[:, None], g.battery[:, None]
    is_open = candidate_open(buffered, there, back, energy, per_slot, battery)
    mask[:, 1 : 1 + cand.shape[1]] = is_open
    features = candidate_features(
        ARRAY, is_open, r.take(r.fill, cand), buffered, r.take(r.capacity, cand), r.take(r.since_s, cand),
        r.slot_s[:, None], there, back, t.relay_x[cand] - g.x[:, None], t.relay_y[cand] - g.y[:, None], t.grid_size,
        g.move_j[:, None], battery,
    )
    _fill_block(out, N_GLOBAL, features)
    return out, mask, cand


def _by_layout(observations: Sequence[Observation]) -> list[tuple[list[int], _Rows]]:
    """The batch split by layout: [(row indices, their columns)]."""
    groups: dict[int, tuple[Layout, list[int]]] = {}
    for i, o in enumerate(observations):
        lay = layout_of(o)
        groups.setdefault(id(lay), (lay, []))[1].append(i)
    return [(idx, _Rows(lay, [observations[i] for i in idx])) for lay, idx in groups.values()]


def encode_moves_batch(observations: Sequence[Observation]) -> tuple[np.ndarray, np.ndarray]:
    """``encode_moves`` of every observation at once: features (n, MOVES_DIM) and masks (n, N_MOVES)."""
    n = len(observations)
    out = np.zeros((n, MOVES_DIM), dtype=np.float32)
    mask = np.zeros((n, N_MOVES), dtype=bool)
    for idx, r in _by_layout(observations) if n else ():
        if len(idx) == n:
            return _moves_rows(r)
        out[idx], mask[idx] = _moves_rows(r)
    return out, mask


def encode_targets_batch(observations: Sequence[Observation]) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """``encode_targets`` of every observation at once: features, masks and each one's candidates."""
    n = len(observations)
    out = np.zeros((n, TARGETS_DIM), dtype=np.float32)
    mask = np.zeros((n, N_TARGET_ACTIONS), dtype=bool)
    cands: list = [None] * n
    for idx, r in _by_layout(observations) if n else ():
        out[idx], mask[idx], cand = _targets_rows(r)
        for i, row in zip(idx, cand):
            cands[i] = row
    return out, mask, cands
