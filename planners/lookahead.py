"""Lookahead: receding-horizon choice of the next few stops, for expected bits per joule.

At every decision the planner scores short plans and follows the first step of the best one.
Parameters (constructor, all with defaults) are in parentheses.

- **Inflow.** Each relay's inflow is estimated from the observation alone, as the DQN encoder does
  (``planners.dqn.encoding.relay_columns``): buffered bits / time since its last collection (since
  the episode start if never collected), at least one slot. A buffer starts again from (nearly)
  empty after a collection, so this is its recent mean rate and needs no history. For the overflow
  risk only, the rate is at least the relay's long-run mean ((collected + buffered) / time) and is
  raised by ``inflow_margin`` (0.5), so a quiet spell or a burst does not fill a buffer unseen.
- **Candidates.** Relays are ranked by the bits expected in them on arrival after the longest wait
  considered, plus the weighted bits they would drop by then (see Losses), per slot of the round
  trip here -> relay -> safe spot; the best ``candidates`` (8) enter the enumeration, relays with
  neither bits nor a risk of overflow by then never do.
- **Plans.** Every ordered sequence of 1..``depth`` (3) distinct candidates, started either *now*
  from here, or from the nearest safe spot after going there and parking ``w`` slots (``waits``:
  1, 4, 16, 64; also 0 when the node is not on a safe spot). A stop's expected bits on arrival are
  ``min(capacity, buffered + inflow * arrival_time)`` (nothing after the horizon), collected at the
  link rate over the slots that takes; its energy is the travel (move energy per slot, steps into
  range as ``planners.navigation`` counts them), the dwell slots, the reception energy, and after
  the last stop the way back to a safe spot (``Layout.back``). All plans are costed over the same
  stretch of time (until the latest one ends): slots a plan does not fly are spent parked, at the
  pad's ``park_energy_j`` (a move per slot when hovering is not allowed), so waiting is cheap but
  not free, and with no hover (every slot a move) the score is simply about bits.
- **Losses.** Bits a candidate would drop (above ``fill_limit`` (1.0) of its capacity, at the risk
  rate) before it is served, or before the plan ends if the plan skips it, count against the plan.
  So do the bits every skipped relay (all relays, not only candidates) will hold at the horizon, in
  the share that no tour after the plan can still fetch: a tour over them is estimated as
  ``tour_factor`` (1.4, about the ratio of a random tour to its nearest-neighbour bound) times the
  sum of each one's shortest edge to another relay or a safe spot, plus the way out of a safe spot,
  plus the slots the link needs to carry their data (recharging time is not in the observation).
- **Score.** ``(bits - drop_weight * lost) / joules`` (``drop_weight``: 2): expected bits per joule
  net of expected losses; a plan that loses more than it collects is ranked by its net loss, below
  every plan that does not. Plans that would not fit the energy left (the worst-case slot energy
  of ``planners.navigation.slot_energy``; a full battery after a recharge when they start from a
  safe spot) are dropped.
- **Move.** If the best plan starts now, head for its first stop (``head_for_relay``; the relay in
  range through ``dwell_or_none``); if it waits, go to / stay parked at the nearest safe spot
  (``go_recharge``). The first stop must pass greedy's guard (``affordable`` for the trip there and
  back to a safe spot), and the cell the move ends on must keep a way to a safe spot (greedy's
  dwell guard misses a dwell step out of range when hovering is not allowed).

Waiting on the pad costs almost nothing while buffers fill, so the planner leaves when waiting
longer would start losing data (or run into the horizon): few trips, full buffers, little overflow,
and a last sweep before the end. The planner keeps no state and draws nothing at random: its answer
depends on the observation only, and what it caches per relay layout is a pure function of it.
Cost: one decision scores (1 + len(waits)) x (N + N(N-1) + N(N-1)(N-2)) plans in NumPy (2,400 for
the defaults), independent of K but for O(K) set-up.
"""

from __future__ import annotations

from functools import lru_cache
from weakref import WeakKeyDictionary

import numpy as np

from planners.base import Planner
from planners.greedy import dwell_or_none, go_recharge
from planners.navigation import (
    affordable,
    head_for_relay,
    layout,
    nearest_safe_steps,
    reduction_array,
    relay_in_range,
    slot_energy,
    trip_slots,
)
from simulator.moves import Move
from simulator.observation import Decision, Observation

NEG = -np.inf


def _best_plan(value: np.ndarray) -> tuple[int, int] | None:
    """(row, column) of the best score (the first of equals), None when no plan has a score."""
    row, col = divmod(int(np.argmax(value)), value.shape[1])
    return None if value[row, col] == NEG else (row, col)


def _steps(px, py, tx, ty, radius: float) -> np.ndarray:
    """``navigation.steps_into_range``, vectorised over NumPy arrays of cells."""
    big, red = reduction_array(radius)
    dx, dy = np.abs(px - tx), np.abs(py - ty)
    return dx + dy - red[np.minimum(dx, big), np.minimum(dy, big)]


_edges: WeakKeyDictionary = WeakKeyDictionary()  # Layout -> each relay's shortest edge


def _nearest_edges(obs: Observation, rx: np.ndarray, ry: np.ndarray, back: np.ndarray) -> np.ndarray:
    """Per relay, the fewest slots from it into another relay's range or to a safe spot (as
    ``Layout.back`` counts it); cached per layout, so it is a pure function of the observation."""
    geo = layout(obs)
    found = _edges.get(geo)
    if found is None:
        found = back.copy()
        for i in range(0, len(rx), 256):  # rows in chunks: bounded memory for large layouts
            block = np.maximum(1, _steps(rx[i:i + 256, None], ry[i:i + 256, None], rx[None, :], ry[None, :], obs.range_cells))
            block[np.arange(len(block)), np.arange(i, i + len(block))] = np.iinfo(np.int64).max
            found[i:i + 256] = np.minimum(found[i:i + 256], block.min(axis=1))
        _edges[geo] = found
    return found


@lru_cache(maxsize=64)
def _levels(n: int, depth: int) -> tuple[list[tuple[np.ndarray | None, np.ndarray]], np.ndarray, np.ndarray]:
    """The ordered sequences of 1..depth distinct indices below n, by length, each level in
    lexicographic order and built by appending one stop to a sequence of the level before:
    per level (parent index in the level before or None, appended stop); then, over all levels in
    that order, each sequence's first stop and the stops it visits (S x n)."""
    levels = [(None, np.arange(n))]
    seqs = [(j,) for j in range(n)]
    every = list(seqs)
    for _ in range(1, min(depth, n)):
        grown = [(pi, seq + (j,)) for pi, seq in enumerate(seqs) for j in range(n) if j not in seq]
        seqs = [seq for _, seq in grown]
        every += seqs
        levels.append((np.array([pi for pi, _ in grown]), np.array([seq[-1] for seq in seqs])))
    visited = np.zeros((len(every), n), dtype=bool)
    for i, seq in enumerate(every):
        visited[i, list(seq)] = True
    return levels, np.array([seq[0] for seq in every]), visited


class LookaheadPlanner(Planner):
    name = "lookahead"
    costly = True
    description = (
        "receding horizon: best expected bits per joule over the next 1..3 stops (or parking on a "
        "safe spot until waiting would lose data), from per-relay inflow estimates; greedy's energy guard"
    )

    def __init__(
        self,
        candidates: int = 8,
        depth: int = 3,
        waits: tuple[int, ...] = (1, 4, 16, 64),
        drop_weight: float = 2.0,
        inflow_margin: float = 0.5,
        fill_limit: float = 1.0,
        tour_factor: float = 1.4,
    ):
        if candidates < 1 or depth < 1:
            raise ValueError("candidates and depth must be at least 1")
        if any(w < 1 for w in waits):
            raise ValueError("waits must be positive numbers of slots")
        self.candidates = int(candidates)
        self.depth = int(depth)
        self.waits = tuple(sorted({int(w) for w in waits}))
        self.drop_weight = float(drop_weight)
        self.inflow_margin = float(inflow_margin)
        if not 0 < fill_limit <= 1:
            raise ValueError("fill_limit must be in (0, 1]")
        self.fill_limit = float(fill_limit)
        self.tour_factor = float(tour_factor)

    # --- the pieces ----------------------------------------------------------------------------

    def plan(self, obs: Observation) -> tuple[int | None, bool, float]:
        """The best plan: (column index of its first stop, or None when no plan collects anything;
        whether it starts now rather than from a safe spot; its score)."""
        scored = self.scores(obs)
        best = None if scored is None else _best_plan(scored[2])
        if best is None:
            return None, False, NEG
        cand, lead, value = scored
        row, col = best
        return int(cand[lead[col]]), row == 0, float(value[row, col])

    def first_stop_values(self, obs: Observation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per candidate (relay column indices, best ranked first): the score of the best plan
        that heads for it now, and of the best plan that first parks on the nearest safe spot
        (``NEG`` where no such plan fits the energy or collects anything)."""
        return self.plan_values(obs)[:3]

    def plan_values(self, obs: Observation) -> tuple[np.ndarray, np.ndarray, np.ndarray, int | None]:
        """``first_stop_values`` and the index (into the candidates) of the first stop of the best
        plan when it starts now, as ``plan`` breaks ties (None if it waits or nothing collects)."""
        scored = self.scores(obs)
        if scored is None:
            return np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0), None
        cand, lead, value = scored
        now = np.full(len(cand), NEG)
        later = np.full(len(cand), NEG)
        np.maximum.at(now, lead, value[0])
        if len(value) > 1:
            np.maximum.at(later, lead, value[1:].max(axis=0))
        best = _best_plan(value)
        pick = int(lead[best[1]]) if best is not None and best[0] == 0 else None
        return cand, now, later, pick

    def scores(self, obs: Observation) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Every plan's score: (candidate relay columns, each plan column's first stop as an index
        into them, scores (rows: started now, then after each wait; one column per sequence)), or
        None when no relay is worth a plan."""
        rel = obs.relays
        k = len(rel.id)
        if k == 0:
            return None
        back_all = np.asarray(layout(obs).back, dtype=np.int64)
        rx = np.asarray(rel.x, dtype=np.int64)
        ry = np.asarray(rel.y, dtype=np.int64)
        now, slot = obs.time_s, obs.slot_s
        left = obs.horizon_s - now
        x, y = obs.position
        r = obs.range_cells
        per_slot = slot_energy(obs)
        move_j = obs.move_energy_j
        hover = Move.hover in obs.allowed_moves
        on_safe = [x, y] in obs.safe_spots
        park_j = obs.park_energy_j if hover else move_j
        dwell_j = (min(move_j, obs.hover_energy_j) if r >= 1 else obs.hover_energy_j) if hover else 2 * move_j
        budget = obs.link_rate_bps * slot

        buf = np.asarray(rel.buffered_bits, dtype=np.float64)
        cap = np.asarray(rel.capacity_bits, dtype=np.float64)
        since = np.array([now if t is None else now - t for t in rel.last_collected_s], dtype=np.float64)
        rate = buf / np.maximum(since, slot)
        # the long-run mean (everything collected or buffered so far), a floor for the overflow risk
        mean = (np.asarray(rel.collected_bits, dtype=np.float64) + buf) / max(now, slot)

        here = np.maximum(1, _steps(x, y, rx, ry, r))
        h, spot = nearest_safe_steps(x, y, obs)
        home = np.maximum(1, _steps(spot[0], spot[1], rx, ry, r))

        # rank: bits expected on arrival after the longest wait, per slot of the round trip
        horizon_t = np.minimum((here + self.waits[-1]) * slot, left)
        expect = np.minimum(cap, buf + rate * horizon_t)
        risk = np.maximum(rate, mean) * (1.0 + self.inflow_margin)
        overflow = np.maximum(0.0, buf + risk * horizon_t - self.fill_limit * cap)
        score = (expect + self.drop_weight * overflow) / (here + back_all)
        order = np.lexsort((np.arange(k), -score))
        cand = order[: self.candidates]
        cand = cand[score[cand] > 0]
        n = len(cand)
        if n == 0:
            return None

        # rows: the plan started now from here, then parked w slots at the nearest safe spot
        home_waits = list(self.waits) if on_safe else [0, *self.waits]
        rows = 1 + len(home_waits)
        first = np.empty((rows, n), dtype=np.int64)
        first[0] = here[cand]
        first[1:] = home[cand]
        t0 = np.zeros(rows)
        e0 = np.zeros(rows)
        w = np.asarray(home_waits, dtype=np.float64)
        t0[1:] = (h + w) * slot
        e0[1:] = h * move_j + w * park_j
        spare = obs.energy_j - 1e-6 * obs.battery_j  # as in navigation.affordable
        at_home = obs.energy_j - h * per_slot
        refill = obs.battery_j if at_home < obs.recharge_below * obs.battery_j else at_home
        cap_slots = np.empty(rows)
        cap_slots[0] = spare / per_slot if per_slot > 0 else np.inf
        cap_slots[1:] = (refill - 1e-6 * obs.battery_j) / per_slot if per_slot > 0 else np.inf

        cb, cc, crate = buf[cand], cap[cand], rate[cand]
        hi = risk[cand]
        room = cc * self.fill_limit
        cx, cy = rx[cand], ry[cand]
        pair = np.maximum(1, _steps(cx[:, None], cy[:, None], cx[None, :], cy[None, :], r))
        back = back_all[cand]
        rx_j = obs.rx_j_per_bit
        levels, lead, visited = _levels(n, self.depth)

        # plans level by level (sequences of 1, 2, ... stops), each extending one of the level before
        done = []  # per level: (energy, slots, end, bits, drops)
        state = None
        for parent, stop in levels:
            if parent is None:
                travel = first
                t, energy = t0[:, None], e0[:, None]
                slots = bits = drops = 0.0
            else:
                t, energy, slots, bits, drops = (a[:, parent] for a in state[:5])
                travel = pair[state[5][parent], stop]
            arrive = t + travel * slot
            got = np.minimum(cc[stop], cb[stop] + crate[stop] * arrive)
            latest = float(arrive.max())
            if latest > left + 1e-9:
                got = np.where(arrive <= left + 1e-9, got, 0.0)
            if (cb + hi * min(latest, left) > room).any():  # some stop may overflow before it is served
                drops = drops + np.maximum(0.0, cb[stop] + hi[stop] * np.minimum(arrive, left) - room[stop])
            dwell = np.maximum(0.0, np.ceil(got / budget - 1e-9) - 1.0)
            t = arrive + dwell * slot
            energy = energy + travel * move_j + dwell * dwell_j + got * rx_j
            slots = slots + travel + dwell
            bits = bits + got
            state = (t, energy, slots, bits, np.broadcast_to(drops, t.shape), stop)
            home_slots = back[stop]
            done.append((energy + home_slots * move_j, slots + home_slots, t + home_slots * slot, bits, state[4]))
        energy, slots, end, bits, drops = (np.concatenate([d[i] for d in done], axis=1) for i in range(5))

        # skipped candidates overflowing before the plan ends
        clipped = np.minimum(end, left)
        risky = np.flatnonzero(cb + hi * float(clipped.max()) > room)
        if len(risky):
            over = np.maximum(0.0, cb[risky] + hi[risky] * clipped[:, :, None] - room[risky])
            drops = drops + (over * ~visited[:, risky]).sum(axis=2)
        # Relays a plan skips (all of them, not only the candidates) still hold their data at the
        # horizon unless trips after the plan fetch it. A tour from a safe spot over them takes at
        # least the sum of each one's shortest edge (to another relay or a safe spot) plus the
        # shortest way out of a safe spot; the share of it that no longer fits is counted as lost.
        at_end = np.minimum(cap, buf + rate * left)
        held = at_end > 0
        edge = _nearest_edges(obs, rx, ry, back_all) * held
        edge_sum = edge.sum() + (back_all[held].min() if held.any() else 0)
        late_sum = at_end.sum()
        if float(end.max()) + (self.tour_factor * edge_sum + late_sum / budget) * slot > left:
            late = late_sum - visited @ at_end[cand]
            tour = (self.tour_factor * (edge_sum - visited @ edge[cand]) + late / budget) * slot
            unfetched = 1.0 - np.clip((left - end) / np.maximum(tour, slot), 0.0, 1.0)
            drops = drops + unfetched * late
        # Every plan is scored over the same stretch of time, parked after its own end: the slots a
        # plan does not fly are spent waiting anyway, so waiting is cheap, not free.
        window = min(float(end.max()), left)
        energy = energy + np.maximum(0.0, window - end) * (park_j / slot)
        net = bits - self.drop_weight * drops
        value = np.where(net >= 0, net / np.maximum(energy, 1e-12), net)
        value[(slots > cap_slots[:, None]) | (bits <= 0)] = NEG
        value[0, ~(here[cand] + back < cap_slots[0])[lead]] = NEG  # greedy's guard on a plan started now
        return cand, lead, value

    # --- the contract --------------------------------------------------------------------------

    def decide(self, obs: Observation) -> Decision:
        stop, now, _ = self.plan(obs)
        if stop is None or not now:
            return go_recharge(obs)
        chosen = None
        if stop == relay_in_range(obs):
            chosen = dwell_or_none(obs)
        if chosen is None:
            there, back = trip_slots(obs, stop)
            if not affordable(obs, there + back):
                return go_recharge(obs)
            chosen = head_for_relay(obs, stop)
        # Greedy's guard bounds the way home from anywhere in the relay's range; a dwell slot
        # without hover can step out of it (range 0: every other slot off the relay), so also
        # check that the cell this move ends on still has a way to a safe spot.
        x, y = obs.position
        dx, dy = chosen.move.delta
        nx, ny = x + dx, y + dy
        if not (0 <= nx < obs.grid_size and 0 <= ny < obs.grid_size):
            nx, ny = x, y
        if not affordable(obs, 1 + nearest_safe_steps(nx, ny, obs)[0]):
            return go_recharge(obs)
        return chosen


LOOKAHEAD = LookaheadPlanner()  # the default planner; stateless, so the encoders and macros share it
