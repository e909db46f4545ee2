"""Observation -> network input, computed from the Observation contract only.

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
from typing import Sequence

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


MOVE_FEATURES = 4  # per move: open, destination is safe spot, parks, steps-to-safe after
RELAY_FEATURES = 10
MOVES_DIM = N_GLOBAL + N_MOVES * MOVE_FEATURES + RELAY_SLOTS * RELAY_FEATURES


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


# --- the fast path: per-layout tables + one vectorised pass over a batch -------------------------
#
# Everything geometric (steps into a relay's range, steps to the nearest safe spot, where each move
# lands) depends only on the cell and the layout (grid size, relay cells, safe spots, range), so it
# is tabulated once per layout for every cell of the grid; an observation then only looks its cell
# up and adds what changes every slot (energy, time, buffers). The features are computed with the
# very same arithmetic as the reference functions above (checked by tests/test_dqn_encoding.py), so
# the encoding version does not change.


class _Layout:
    """Per-cell tables of one (grid size, relay cells, safe spots, range)."""

    def __init__(self, m: int, rx: tuple, ry: tuple, spots: tuple, radius: float):
        self.m = m
        n = m * m
        cx, cy = np.divmod(np.arange(n, dtype=np.int64), m)  # cell c = x * m + y
        big, table = _reduction_table(radius)
        tab = np.asarray(table, dtype=np.int64).reshape(big + 1, big + 1)
        self.rx = np.asarray(rx, dtype=np.int64)
        self.ry = np.asarray(ry, dtype=np.int64)
        sp = np.asarray(spots, dtype=np.int64).reshape(-1, 2)
        d = np.abs(cx[:, None] - sp[:, 0]) + np.abs(cy[:, None] - sp[:, 1])
        self.safe_d = d.min(axis=1)
        near = sp[np.argmin(d, axis=1)]
        self.near_x, self.near_y = near[:, 0].copy(), near[:, 1].copy()
        self.is_safe = self.safe_d == 0
        # Relays: Manhattan distance and steps into range from every cell.
        dx = np.abs(cx[:, None] - self.rx[None, :])
        dy = np.abs(cy[:, None] - self.ry[None, :])
        self.dist = dx + dy
        self.steps = self.dist - tab[np.minimum(dx, big), np.minimum(dy, big)]
        # Moves: where each lands (clamped), and whether it stays on the grid.
        deltas = np.array([mv.delta for mv in MOVE_ORDER], dtype=np.int64)
        nx, ny = cx[:, None] + deltas[:, 0], cy[:, None] + deltas[:, 1]
        self.ingrid = (nx >= 0) & (nx < m) & (ny >= 0) & (ny < m)
        self.nb = np.clip(nx, 0, m - 1) * m + np.clip(ny, 0, m - 1)  # (n, 5)
        self.back = self.safe_d[self.nb]  # steps to a safe spot after each (in-grid) move
        hover = np.array([mv is Move.hover for mv in MOVE_ORDER])
        self.park = hover[None, :] & self.is_safe[:, None]  # (n, 5)
        static = np.empty((n, N_MOVES, MOVE_FEATURES - 1), dtype=np.float64)
        static[:, :, 0] = self.is_safe[self.nb]
        static[:, :, 1] = self.park
        static[:, :, 2] = self.back / m
        self.move_static = static
        # How each of the four moves changes the steps into every relay's range: (n, K, 4).
        self.delta = np.stack([self.steps[self.nb[:, j]] - self.steps for j in range(4)], axis=-1)
        # Targets: slots from a relay to a safe spot (bound), as in trip_cost_slots.
        relay_cell = self.rx * m + self.ry
        self.back_t = self.safe_d[relay_cell] + int(math.floor(radius + EPS))
        self._lists = None

    def lists(self) -> tuple:
        """The same tables as Python lists, for the one-observation path (no per-op NumPy overhead)."""
        if self._lists is None:
            self._lists = (
                self.safe_d.tolist(), self.near_x.tolist(), self.near_y.tolist(), self.is_safe.tolist(),
                self.steps.tolist(), self.dist.tolist(), self.back.tolist(), self.ingrid.tolist(),
                self.park.tolist(), self.move_static.reshape(len(self.safe_d), -1).tolist(),
                self.delta.tolist(), self.back_t.tolist(), self.rx.tolist(), self.ry.tolist(),
            )
        return self._lists


# Tables hold about grid_size**2 * (relays + 1) * 6 integers; a layout bigger than this (a foreign
# observation may claim any grid) is encoded directly, observation by observation, with the original
# code (the same numbers, slower).
TABLE_LIMIT = 1_000_000


def _tabulable(obs: Observation) -> bool:
    return obs.grid_size * obs.grid_size * (len(obs.relays.id) + 1) <= TABLE_LIMIT


_LAYOUTS: dict[tuple, _Layout] = {}
_last_layout: list = [(None, None, None, None, None, None)]  # [(x list, y list, spots, m, radius, layout)]
_ALLOWED: dict[tuple, tuple[np.ndarray, bool, list[bool]]] = {}


def _reduction_table(radius: float):
    from planners.navigation import _reduction_table as table

    return table(radius)


def _layout_of(obs: Observation) -> _Layout:
    rel = obs.relays
    last = _last_layout[0]  # one tuple, read once: safe if another thread replaces it meanwhile
    if (rel.x is last[0] and rel.y is last[1] and obs.safe_spots is last[2] and obs.grid_size == last[3]
            and obs.range_cells == last[4]):
        return last[5]
    key = (obs.grid_size, obs.range_cells, tuple(rel.x), tuple(rel.y), tuple(map(tuple, obs.safe_spots)))
    found = _LAYOUTS.get(key)
    if found is None:
        if len(_LAYOUTS) >= 64:
            _LAYOUTS.clear()
        found = _LAYOUTS[key] = _Layout(key[0], key[2], key[3], key[4], key[1])
    _last_layout[0] = (rel.x, rel.y, obs.safe_spots, obs.grid_size, obs.range_cells, found)
    return found


def _allowed_of(obs: Observation) -> tuple[np.ndarray, bool, list[bool]]:
    key = tuple(obs.allowed_moves)
    found = _ALLOWED.get(key)
    if found is None:
        if len(_ALLOWED) >= 256:
            _ALLOWED.clear()
        flags = [mv in key for mv in MOVE_ORDER]
        found = _ALLOWED[key] = (np.array(flags), Move.hover in key, flags)
    return found


class _Group:
    """The per-observation numbers of a batch of observations sharing one layout."""

    def __init__(self, lay: _Layout, observations: Sequence[Observation]):
        m = lay.m
        self.lay = lay
        self.n = len(observations)
        sc = np.array(
            [(o.energy_j, o.battery_j, o.move_energy_j, o.hover_energy_j, o.slot_s, o.link_rate_bps,
              o.rx_j_per_bit, o.time_s, o.horizon_s, o.position[0], o.position[1]) for o in observations],
            dtype=np.float64,
        ).reshape(-1, 11)
        self.E, self.B, self.mv_e, self.hv_e, self.slot, link, rxj, self.t, self.hor = sc[:, :9].T
        self.x = sc[:, 9].astype(np.int64)
        self.y = sc[:, 10].astype(np.int64)
        self.c = self.x * m + self.y
        allowed = [_allowed_of(o) for o in observations]
        self.allowed = np.array([a[2] for a in allowed]).reshape(-1, N_MOVES)
        self.hover_ok = np.array([a[1] for a in allowed], dtype=np.float64)
        self.per_slot = np.maximum(self.mv_e, self.hv_e) + link * self.slot * rxj
        k = self.k = len(lay.rx)
        if k:
            buf = np.array([o.relays.buffered_bits for o in observations], dtype=np.float64)
            cap = np.array([o.relays.capacity_bits for o in observations], dtype=np.float64)
            last = np.array([o.relays.last_collected_s for o in observations], dtype=np.float64)
            now = self.t[:, None]
            since = np.where(np.isnan(last), now, now - last)
            rate = buf / np.maximum(since, self.slot[:, None])
            self.buf, self.cap = buf, cap
            self.fill = buf / cap
            self.rfh = rate * 3600.0 / cap
            with np.errstate(divide="ignore", invalid="ignore"):
                self.htf = np.where(rate > 0, (cap - buf) / np.maximum(rate, EPS) / 3600.0, 24.0)

    def global_features(self, out: np.ndarray) -> None:
        lay, c, E, B = self.lay, self.c, self.E, self.B
        m = lay.m
        ps = self.per_slot
        pos = ps > 0
        safe = lay.safe_d[c]
        with np.errstate(divide="ignore", invalid="ignore"):
            margin = np.where(pos, E / ps - safe, 1e6)
            batt_slots = np.where(pos, B / ps, 1e6)
        tod = 2 * math.pi * (self.t % DAY_S) / DAY_S
        remaining_h = np.maximum(0.0, self.hor - self.t) / 3600.0
        g = out[:, :N_GLOBAL]
        g[:, 0] = E / B
        g[:, 1] = np.clip(margin / batt_slots, -1, 1)
        g[:, 2] = lay.is_safe[c]
        g[:, 3] = (lay.near_x[c] - self.x) / m
        g[:, 4] = (lay.near_y[c] - self.y) / m
        g[:, 5] = np.minimum(1.0, safe * self.mv_e / B * 4)
        g[:, 6] = np.sin(tod)
        g[:, 7] = np.cos(tod)
        g[:, 8] = np.minimum(1.0, remaining_h / 4.0)
        g[:, 9] = np.minimum(1.0, remaining_h / 0.5)
        g[:, 10] = self.hover_ok
        g[:, 11] = min(1.0, self.k / 10.0)
        if self.k:
            s = self.fill.sum(axis=1)
            g[:, 12] = s / self.k
            g[:, 13] = self.fill.max(axis=1)
            g[:, 14] = s / 10.0
        else:
            g[:, 12:15] = 0.0
        g[:, 15] = np.minimum(1.0, self.hv_e / np.maximum(self.mv_e, EPS) / 2)

    def move_mask(self, observations: Sequence[Observation]) -> np.ndarray:
        lay, c = self.lay, self.c
        back = lay.back[c]
        E, ps = self.E[:, None], self.per_slot[:, None]
        ok = lay.park[c] | ((back == 0) & (E > ps * (1 + 1e-6))) | (E - (1 + back) * ps > 1e-6 * self.B[:, None])
        mask = self.allowed & lay.ingrid[c] & ok
        for i in np.flatnonzero(~mask.any(axis=1)):  # cannot happen from a reachable state
            from planners.navigation import move_toward

            o = observations[i]
            j = int(c[i])
            mv = move_toward(o, int(lay.near_x[j]), int(lay.near_y[j]), 0.0)
            mask[i, MOVE_ORDER.index(mv)] = True
        return mask


def _groups(observations: Sequence[Observation]) -> list[tuple[np.ndarray | None, _Group]]:
    """Split a batch by layout: [(row indices or None for all rows, group)]."""
    lays = [_layout_of(o) for o in observations]
    first = lays[0]
    if all(lay is first for lay in lays):
        return [(None, _Group(first, observations))]
    rows: dict[int, list[int]] = {}
    by_id: dict[int, _Layout] = {}
    for i, lay in enumerate(lays):
        rows.setdefault(id(lay), []).append(i)
        by_id[id(lay)] = lay
    return [
        (np.asarray(idx), _Group(by_id[key], [observations[i] for i in idx])) for key, idx in rows.items()
    ]


def _encode_moves_group(g: _Group, observations: Sequence[Observation]) -> tuple[np.ndarray, np.ndarray]:
    lay, c = g.lay, g.c
    out = np.zeros((g.n, MOVES_DIM), dtype=np.float32)
    g.global_features(out)
    mask = g.move_mask(observations)
    mv = out[:, N_GLOBAL : N_GLOBAL + N_MOVES * MOVE_FEATURES].reshape(g.n, N_MOVES, MOVE_FEATURES)
    mv[:, :, 0] = mask
    mv[:, :, 1:] = lay.move_static[c]
    if g.k:
        steps = lay.steps[c]  # (n, K)
        kk = min(g.k, RELAY_SLOTS)
        order = np.lexsort((-g.fill, steps), axis=-1)[:, :kk]
        st = np.take_along_axis(steps, order, axis=1)
        rel = np.empty((g.n, kk, RELAY_FEATURES), dtype=np.float64)
        rel[:, :, 0] = 1.0
        rel[:, :, 1] = np.take_along_axis(g.fill, order, axis=1)
        rel[:, :, 2] = np.minimum(1.0, np.take_along_axis(g.rfh, order, axis=1) / 2)
        rel[:, :, 3] = np.minimum(1.0, np.take_along_axis(g.htf, order, axis=1) / 4)
        rel[:, :, 4] = st / lay.m
        rel[:, :, 5] = st == 0
        rel[:, :, 6:] = lay.delta[c[:, None], order]
        o = N_GLOBAL + N_MOVES * MOVE_FEATURES
        out[:, o : o + kk * RELAY_FEATURES] = rel.reshape(g.n, kk * RELAY_FEATURES)
    return out, mask


def _encode_targets_group(g: _Group) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    lay, c = g.lay, g.c
    out = np.zeros((g.n, TARGETS_DIM), dtype=np.float32)
    g.global_features(out)
    mask = np.zeros((g.n, N_TARGET_ACTIONS), dtype=bool)
    mask[:, PARK] = True
    kk = min(g.k, CANDIDATES)
    if not kk:
        return out, mask, np.zeros((g.n, 0), dtype=np.int64)
    cand = np.lexsort((lay.dist[c], -g.fill), axis=-1)[:, :kk]
    there = np.take_along_axis(lay.steps[c], cand, axis=1)
    back = lay.back_t[cand]
    E, B, ps = g.E[:, None], g.B[:, None], g.per_slot[:, None]
    ok = (np.take_along_axis(g.buf, cand, axis=1) > 0) & (E - (there + back + 2) * ps > 1e-6 * B)
    mask[:, 1 : 1 + kk] = ok
    slot_h = (g.slot / 3600.0)[:, None]
    fill = np.take_along_axis(g.fill, cand, axis=1)
    rfh = np.take_along_axis(g.rfh, cand, axis=1)
    htf = np.take_along_axis(g.htf, cand, axis=1)
    mve = g.mv_e[:, None]
    m = lay.m
    slack = htf - there * slot_h
    f = np.empty((g.n, kk, CANDIDATE_FEATURES), dtype=np.float64)
    f[:, :, 0] = 1.0
    f[:, :, 1] = ok
    f[:, :, 2] = fill
    f[:, :, 3] = np.minimum(1.5, fill + rfh * there * slot_h)
    f[:, :, 4] = np.minimum(1.0, rfh / 2)
    f[:, :, 5] = np.minimum(1.0, htf / 4)
    f[:, :, 6] = np.minimum(1.0, there * mve / B * 4)
    f[:, :, 7] = np.minimum(1.0, there * slot_h * 2)
    f[:, :, 8] = np.minimum(1.0, back * mve / B * 4)
    f[:, :, 9] = there == 0
    f[:, :, 10] = (lay.rx[cand] - g.x[:, None]) / m
    f[:, :, 11] = (lay.ry[cand] - g.y[:, None]) / m
    f[:, :, 12] = np.clip(slack, -1.0, 1.0)
    f[:, :, 13] = np.clip(slack * 4, -1.0, 1.0)
    out[:, N_GLOBAL : N_GLOBAL + kk * CANDIDATE_FEATURES] = f.reshape(g.n, kk * CANDIDATE_FEATURES)
    return out, mask, cand


def _split(observations, batch, direct, dims):
    """A batch holding layouts too big to tabulate: those directly, the others as one batch."""
    n = len(observations)
    out = np.zeros((n, dims[0]), dtype=np.float32)
    mask = np.zeros((n, dims[1]), dtype=bool)
    extra: list = [None] * n
    small = [i for i, o in enumerate(observations) if _tabulable(o)]
    if small:
        res = batch([observations[i] for i in small])
        out[small], mask[small] = res[0], res[1]
        for j, i in enumerate(small):
            extra[i] = res[2][j] if len(res) > 2 else None
    for i, o in enumerate(observations):
        if not _tabulable(o):
            res = direct(o)
            out[i], mask[i] = res[0], res[1]
            extra[i] = res[2] if len(res) > 2 else None
    return (out, mask) if batch is encode_moves_batch else (out, mask, extra)


def encode_moves_batch(observations: Sequence[Observation]) -> tuple[np.ndarray, np.ndarray]:
    """``encode_moves`` of every observation at once: features (n, MOVES_DIM) and masks (n, N_MOVES)."""
    n = len(observations)
    if n == 0:
        return np.zeros((0, MOVES_DIM), dtype=np.float32), np.zeros((0, N_MOVES), dtype=bool)
    if not all(_tabulable(o) for o in observations):
        return _split(observations, encode_moves_batch, _direct_encode_moves, (MOVES_DIM, N_MOVES))
    groups = _groups(observations)
    if groups[0][0] is None:
        return _encode_moves_group(groups[0][1], observations)
    out = np.zeros((n, MOVES_DIM), dtype=np.float32)
    mask = np.zeros((n, N_MOVES), dtype=bool)
    for idx, g in groups:
        out[idx], mask[idx] = _encode_moves_group(g, [observations[i] for i in idx])
    return out, mask


def encode_targets_batch(observations: Sequence[Observation]) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """``encode_targets`` of every observation at once: features, masks and each one's candidates."""
    n = len(observations)
    if n == 0:
        return np.zeros((0, TARGETS_DIM), dtype=np.float32), np.zeros((0, N_TARGET_ACTIONS), dtype=bool), []
    if not all(_tabulable(o) for o in observations):
        return _split(observations, encode_targets_batch, _direct_encode_targets, (TARGETS_DIM, N_TARGET_ACTIONS))
    groups = _groups(observations)
    if groups[0][0] is None:
        out, mask, cand = _encode_targets_group(groups[0][1])
        return out, mask, list(cand)
    out = np.zeros((n, TARGETS_DIM), dtype=np.float32)
    mask = np.zeros((n, N_TARGET_ACTIONS), dtype=bool)
    cands: list = [None] * n
    for idx, g in groups:
        o, mk, cd = _encode_targets_group(g)
        out[idx], mask[idx] = o, mk
        for i, row in zip(idx, cd):
            cands[i] = row
    return out, mask, cands


# One observation: the same arithmetic on Python floats over the layout's tables as lists (NumPy's
# per-call overhead would cost more than the work on a handful of relays).


def _single(obs: Observation):
    lay = _layout_of(obs)
    (safe_d, near_x, near_y, is_safe, steps, dist, back, ingrid, park, mstatic, delta, back_t, rx, ry) = lay.lists()
    hover_ok = _allowed_of(obs)[1]
    m = lay.m
    x, y = obs.position
    c = x * m + y
    e, b = obs.energy_j, obs.battery_j
    mv_e, hv_e = obs.move_energy_j, obs.hover_energy_j
    per_slot = slot_energy(obs)
    rel = obs.relays
    buf = rel.buffered_bits
    cap = rel.capacity_bits
    fill = [u / v for u, v in zip(buf, cap)]
    k = len(fill)
    sd = safe_d[c]
    if per_slot > 0:
        margin, batt_slots = e / per_slot - sd, b / per_slot
    else:
        margin, batt_slots = 1e6, 1e6
    now = obs.time_s
    tod = 2 * math.pi * (now % DAY_S) / DAY_S
    remaining_h = max(0.0, obs.horizon_s - now) / 3600.0
    total = sum(fill)
    glob = [
        e / b,
        min(1.0, max(-1.0, margin / batt_slots)),
        float(is_safe[c]),
        (near_x[c] - x) / m,
        (near_y[c] - y) / m,
        min(1.0, sd * mv_e / b * 4),
        math.sin(tod),
        math.cos(tod),
        min(1.0, remaining_h / 4.0),
        min(1.0, remaining_h / 0.5),
        float(hover_ok),
        min(1.0, k / 10.0),
        total / k if k else 0.0,
        max(fill) if k else 0.0,
        total / 10.0,
        min(1.0, hv_e / max(mv_e, EPS) / 2),
    ]
    slot = obs.slot_s
    last = rel.last_collected_s

    def inflow(i: int) -> tuple[float, float]:
        t = last[i]
        since = now - t if t is not None else now
        u, v = buf[i], cap[i]
        rate = u / max(since, slot)
        return rate * 3600.0 / v, ((v - u) / max(rate, EPS) / 3600.0 if rate > 0 else 24.0)

    return lay, c, glob, fill, inflow, per_slot


def _single_mask_list(obs: Observation, lay: _Layout, c: int, per_slot: float) -> list[bool]:
    lists = lay.lists()
    back, ingrid, park = lists[6][c], lists[7][c], lists[8][c]
    allowed = _allowed_of(obs)[2]
    e = obs.energy_j
    floor_j = 1e-6 * obs.battery_j
    full = e > per_slot * (1 + 1e-6)
    mask = [
        allowed[i] and ingrid[i] and (park[i] or (back[i] == 0 and full) or e - (1 + back[i]) * per_slot > floor_j)
        for i in range(N_MOVES)
    ]
    if not any(mask):
        from planners.navigation import move_toward

        mask[MOVE_ORDER.index(move_toward(obs, lists[1][c], lists[2][c], 0.0))] = True
    return mask


def encode_moves(obs: Observation) -> tuple[np.ndarray, np.ndarray]:
    if not _tabulable(obs):
        return _direct_encode_moves(obs)
    lay, c, vals, fill, inflow, per_slot = _single(obs)
    mask = _single_mask_list(obs, lay, c, per_slot)
    lists = lay.lists()
    st = lists[9][c]
    for i in range(N_MOVES):
        vals.append(1.0 if mask[i] else 0.0)
        vals += st[3 * i : 3 * i + 3]
    k = len(fill)
    if k:
        steps = lists[4][c]
        delta = lists[10][c]
        m = lay.m
        order = sorted(range(k), key=lambda i: (steps[i], -fill[i]))[:RELAY_SLOTS]
        for i in order:
            rfh, htf = inflow(i)
            s = steps[i]
            vals += (1.0, fill[i], min(1.0, rfh / 2), min(1.0, htf / 4), s / m, float(s == 0))
            vals += delta[i]
    out = np.zeros(MOVES_DIM, dtype=np.float32)
    out[: len(vals)] = vals
    return out, np.array(mask)


def encode_targets(obs: Observation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Features, action mask (park + one per candidate) and the candidates' relay column indices."""
    if not _tabulable(obs):
        return _direct_encode_targets(obs)
    lay, c, vals, fill, inflow, per_slot = _single(obs)
    lists = lay.lists()
    k = len(fill)
    mask = np.zeros(N_TARGET_ACTIONS, dtype=bool)
    mask[PARK] = True
    if not k:
        out = np.zeros(TARGETS_DIM, dtype=np.float32)
        out[:N_GLOBAL] = vals
        return out, mask, np.zeros(0, dtype=np.int64)
    steps, dist, back_t, rx, ry = lists[4][c], lists[5][c], lists[11], lists[12], lists[13]
    cand = sorted(range(k), key=lambda i: (-fill[i], dist[i]))[:CANDIDATES]
    m = lay.m
    x, y = obs.position
    e, b, mv_e = obs.energy_j, obs.battery_j, obs.move_energy_j
    floor_j = 1e-6 * b
    buf = obs.relays.buffered_bits
    slot_h = obs.slot_s / 3600.0
    for j, i in enumerate(cand):
        there, back = steps[i], back_t[i]
        ok = buf[i] > 0 and e - (there + back + 2) * per_slot > floor_j
        mask[1 + j] = ok
        rfh, htf = inflow(i)
        slack = htf - there * slot_h
        vals += (
            1.0,
            float(ok),
            fill[i],
            min(1.5, fill[i] + rfh * there * slot_h),
            min(1.0, rfh / 2),
            min(1.0, htf / 4),
            min(1.0, there * mv_e / b * 4),
            min(1.0, there * slot_h * 2),
            min(1.0, back * mv_e / b * 4),
            float(there == 0),
            (rx[i] - x) / m,
            (ry[i] - y) / m,
            min(1.0, max(-1.0, slack)),
            min(1.0, max(-1.0, slack * 4)),
        )
    out = np.zeros(TARGETS_DIM, dtype=np.float32)
    out[: len(vals)] = vals
    return out, mask, np.array(cand, dtype=np.int64)


def move_mask(obs: Observation) -> np.ndarray:
    """Moves that stay on the grid, are allowed, and leave a safe spot reachable with the energy left.

    A move into a safe spot, and parking (hover on a safe spot), are always safe. If nothing passes
    (cannot happen from a reachable state, but a foreign observation may be anything), the move
    towards the nearest safe spot is left open so the planner always has an answer.
    """
    if not _tabulable(obs):
        return _direct_move_mask(obs)
    x, y = obs.position
    lay = _layout_of(obs)
    return np.array(_single_mask_list(obs, lay, x * lay.m + y, slot_energy(obs)))


# --- direct per-observation encoders (the original code), for layouts too big to tabulate ---------


def _direct_move_mask(obs: Observation) -> np.ndarray:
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


def _direct_encode_moves(obs: Observation) -> tuple[np.ndarray, np.ndarray]:
    cols = relay_columns(obs)
    m = obs.grid_size
    x, y = obs.position
    r = obs.range_cells
    spots = np.asarray(obs.safe_spots, dtype=np.int64)
    mask = _direct_move_mask(obs)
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


def _direct_encode_targets(obs: Observation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
