"""FROZEN reference copy of planners/dqn/encoding.py before vectorisation (test-only; do not edit).

The shipped models were trained on these exact features; tests/test_dqn_encoding.py checks the fast
encoder against this one. Original docstring follows.

Observation -> network input, computed from the Observation contract only.

The env, the in-process planners and the HTTP service all call these functions, so a model sees
the same numbers wherever it runs. Every feature is relative or normalised (cells divided by the
grid size, energy by the battery, data by the buffer capacity, time in hours or as time of day),
and relays fill a fixed number of slots with a presence flag, so one model runs on any K and any
grid. Bump the version whenever a feature changes meaning: checkpoints record it and refuse to load
under another.

Two encodings:

* ``moves``   - for the paper's four-move DQN (plus hover): per-move safety and per-relay
  "does this move bring me closer" features; the action is a Move.
* ``targets`` - for the target-picking DQN: action 0 parks at the nearest safe spot, action j >= 1
  heads for the j-th candidate relay (the fullest ones, up to ``CANDIDATES``).
"""

from __future__ import annotations

import math

import numpy as np

from planners.navigation import slot_energy, steps_into_range
from simulator.moves import MOVE_ORDER, Move
from simulator.observation import Observation

MOVES_VERSION = "moves-v1"
TARGETS_VERSION = "targets-v2"
RELAY_SLOTS = 8
CANDIDATES = 8
N_MOVES = len(MOVE_ORDER)
DAY_S = 86400.0
EPS = 1e-9


# --- shared pieces -----------------------------------------------------------------------------


def _safe_steps(x: int, y: int, spots: np.ndarray) -> int:
    return int(np.abs(spots - (x, y)).sum(axis=1).min())


def relay_columns(obs: Observation) -> dict[str, np.ndarray]:
    rel = obs.relays
    now = obs.time_s
    buf = np.asarray(rel.buffered_bits, dtype=np.float64)
    cap = np.asarray(rel.capacity_bits, dtype=np.float64)
    since = np.array([now - t if t is not None else now for t in rel.last_collected_s], dtype=np.float64)
    # After a collection the buffer starts again from (nearly) empty, so fill / elapsed time is the
    # relay's recent inflow; the observation needs no history for it.
    rate = buf / np.maximum(since, obs.slot_s)
    return {
        "x": np.asarray(rel.x, dtype=np.int64),
        "y": np.asarray(rel.y, dtype=np.int64),
        "fill": buf / cap,
        "buf": buf,
        "cap": cap,
        "rate_fills_per_h": rate * 3600.0 / cap,
        "hours_to_full": np.where(rate > 0, (cap - buf) / np.maximum(rate, EPS) / 3600.0, 24.0),
    }


def energy_margin_slots(obs: Observation, x: int, y: int) -> float:
    """Slots the node could still spend after reaching the nearest safe spot from (x, y)."""
    spots = np.asarray(obs.safe_spots, dtype=np.int64)
    per_slot = slot_energy(obs)
    return obs.energy_j / per_slot - _safe_steps(x, y, spots) if per_slot > 0 else 1e6


def global_features(obs: Observation, cols: dict[str, np.ndarray]) -> list[float]:
    m = obs.grid_size
    x, y = obs.position
    spots = np.asarray(obs.safe_spots, dtype=np.int64)
    d = np.abs(spots - (x, y)).sum(axis=1)
    near = spots[int(np.argmin(d))]
    per_slot = slot_energy(obs)
    batt_slots = obs.battery_j / per_slot if per_slot > 0 else 1e6
    tod = 2 * math.pi * (obs.time_s % DAY_S) / DAY_S
    remaining_h = max(0.0, obs.horizon_s - obs.time_s) / 3600.0
    on_safe = float([x, y] in obs.safe_spots)
    fill = cols["fill"]
    return [
        obs.energy_j / obs.battery_j,
        np.clip(energy_margin_slots(obs, x, y) / batt_slots, -1, 1),
        on_safe,
        (near[0] - x) / m,
        (near[1] - y) / m,
        min(1.0, float(d.min()) * obs.move_energy_j / obs.battery_j * 4),
        math.sin(tod),
        math.cos(tod),
        min(1.0, remaining_h / 4.0),
        min(1.0, remaining_h / 0.5),
        float(Move.hover in obs.allowed_moves),
        min(1.0, len(fill) / 10.0),
        float(fill.mean()) if len(fill) else 0.0,
        float(fill.max()) if len(fill) else 0.0,
        float(fill.sum()) / 10.0,
        min(1.0, obs.hover_energy_j / max(obs.move_energy_j, EPS) / 2),
    ]


N_GLOBAL = 16


# --- the four-move encoding ----------------------------------------------------------------------


def move_mask(obs: Observation) -> np.ndarray:
    """Moves that stay on the grid, are allowed, and leave a safe spot reachable with the energy left.

    A move into a safe spot, and parking (hover on a safe spot), are always safe. If nothing passes
    (cannot happen from a reachable state, but a foreign observation may be anything), the move
    towards the nearest safe spot is left open so the planner always has an answer.
    """
    m = obs.grid_size
    x, y = obs.position
    spots = np.asarray(obs.safe_spots, dtype=np.int64)
    per_slot = slot_energy(obs)
    here_safe = [x, y] in obs.safe_spots
    mask = np.zeros(N_MOVES, dtype=bool)
    for i, mv in enumerate(MOVE_ORDER):
        if mv not in obs.allowed_moves:
            continue
        dx, dy = mv.delta
        nx, ny = x + dx, y + dy
        if not (0 <= nx < m and 0 <= ny < m):
            continue
        if mv is Move.hover and here_safe:
            mask[i] = True
            continue
        back = _safe_steps(nx, ny, spots)
        if back == 0 and obs.energy_j > per_slot * (1 + 1e-6):
            mask[i] = True
            continue
        mask[i] = obs.energy_j - (1 + back) * per_slot > 1e-6 * obs.battery_j
    if not mask.any():
        from planners.navigation import move_toward

        near = spots[int(np.argmin(np.abs(spots - (x, y)).sum(axis=1)))]
        mask[MOVE_ORDER.index(move_toward(obs, int(near[0]), int(near[1]), 0.0))] = True
    return mask


MOVE_FEATURES = 4  # per move: open, destination is safe spot, parks, steps-to-safe after
RELAY_FEATURES = 10
MOVES_DIM = N_GLOBAL + N_MOVES * MOVE_FEATURES + RELAY_SLOTS * RELAY_FEATURES


def encode_moves(obs: Observation) -> tuple[np.ndarray, np.ndarray]:
    cols = relay_columns(obs)
    m = obs.grid_size
    x, y = obs.position
    r = obs.range_cells
    spots = np.asarray(obs.safe_spots, dtype=np.int64)
    mask = move_mask(obs)
    out = np.zeros(MOVES_DIM, dtype=np.float32)
    out[:N_GLOBAL] = global_features(obs, cols)
    here_safe = [x, y] in obs.safe_spots
    o = N_GLOBAL
    for i, mv in enumerate(MOVE_ORDER):
        dx, dy = mv.delta
        nx, ny = min(max(x + dx, 0), m - 1), min(max(y + dy, 0), m - 1)
        out[o : o + 4] = (
            mask[i],
            [nx, ny] in obs.safe_spots,
            mv is Move.hover and here_safe,
            _safe_steps(nx, ny, spots) / m,
        )
        o += MOVE_FEATURES
    k = len(cols["fill"])
    if k:
        steps = np.array([steps_into_range(x, y, int(a), int(b), r) for a, b in zip(cols["x"], cols["y"])])
        order = np.lexsort((-cols["fill"], steps))[:RELAY_SLOTS]
        for j, i in enumerate(order):
            rx, ry = int(cols["x"][i]), int(cols["y"][i])
            # How each move changes the number of steps into this relay's range: direction, not map.
            delta = [
                steps_into_range(min(max(x + d[0], 0), m - 1), min(max(y + d[1], 0), m - 1), rx, ry, r) - steps[i]
                for d in (mv.delta for mv in MOVE_ORDER[:4])
            ]
            out[o : o + RELAY_FEATURES] = (
                1.0,
                cols["fill"][i],
                min(1.0, cols["rate_fills_per_h"][i] / 2),
                min(1.0, cols["hours_to_full"][i] / 4),
                steps[i] / m,
                float(steps[i] == 0),
                *delta,
            )
            o += RELAY_FEATURES
    return out, mask


# --- the target-picking encoding -----------------------------------------------------------------

CANDIDATE_FEATURES = 14
TARGETS_DIM = N_GLOBAL + CANDIDATES * CANDIDATE_FEATURES
N_TARGET_ACTIONS = 1 + CANDIDATES
PARK = 0


def candidates(obs: Observation, cols: dict[str, np.ndarray] | None = None) -> np.ndarray:
    """Column indices of the candidate relays, fullest first (ties: nearer, then column order)."""
    cols = cols or relay_columns(obs)
    if len(cols["fill"]) == 0:
        return np.zeros(0, dtype=np.int64)
    x, y = obs.position
    dist = np.abs(cols["x"] - x) + np.abs(cols["y"] - y)
    return np.lexsort((dist, -cols["fill"]))[:CANDIDATES]


def trip_cost_slots(obs: Observation, rx: int, ry: int) -> tuple[int, int]:
    """Slots to get into range of (rx, ry) and, from there, a bound on the slots to a safe spot."""
    x, y = obs.position
    spots = np.asarray(obs.safe_spots, dtype=np.int64)
    there = steps_into_range(x, y, rx, ry, obs.range_cells)
    back = _safe_steps(rx, ry, spots) + int(math.floor(obs.range_cells + EPS))
    return there, back


def encode_targets(obs: Observation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Features, action mask (park + one per candidate) and the candidates' relay column indices."""
    cols = relay_columns(obs)
    m = obs.grid_size
    x, y = obs.position
    per_slot = slot_energy(obs)
    cand = candidates(obs, cols)
    out = np.zeros(TARGETS_DIM, dtype=np.float32)
    out[:N_GLOBAL] = global_features(obs, cols)
    mask = np.zeros(N_TARGET_ACTIONS, dtype=bool)
    mask[PARK] = True
    o = N_GLOBAL
    slot_h = obs.slot_s / 3600.0
    for j, i in enumerate(cand):
        rx, ry = int(cols["x"][i]), int(cols["y"][i])
        there, back = trip_cost_slots(obs, rx, ry)
        # Two extra slots: one to collect, one of slack for receive energy.
        ok = cols["buf"][i] > 0 and obs.energy_j - (there + back + 2) * per_slot > 1e-6 * obs.battery_j
        mask[1 + j] = ok
        arrive_fill = cols["fill"][i] + cols["rate_fills_per_h"][i] * there * slot_h
        out[o : o + CANDIDATE_FEATURES] = (
            1.0,
            float(ok),
            cols["fill"][i],
            min(1.5, arrive_fill),
            min(1.0, cols["rate_fills_per_h"][i] / 2),
            min(1.0, cols["hours_to_full"][i] / 4),
            min(1.0, there * obs.move_energy_j / obs.battery_j * 4),
            min(1.0, there * slot_h * 2),
            min(1.0, back * obs.move_energy_j / obs.battery_j * 4),
            float(there == 0),
            (rx - x) / m,
            (ry - y) / m,
            # Slack: hours between arriving and the buffer overflowing (negative: it will drop).
            np.clip(cols["hours_to_full"][i] - there * slot_h, -1.0, 1.0),
            np.clip((cols["hours_to_full"][i] - there * slot_h) * 4, -1.0, 1.0),
        )
        o += CANDIDATE_FEATURES
    return out, mask, cand
