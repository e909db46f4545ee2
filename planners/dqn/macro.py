"""Macro-actions of the target-picking DQN, turned into moves by the grid path follower.

One macro runs from a decision to the next: ``park`` goes to the nearest safe spot or, already
there, waits parked for ``PARK_SLOTS`` slots (where there is no hover it steps off and back);
``relay`` heads into the chosen relay's range by ``navigation.move_toward``, collects on arrival
and dwells while that relay still holds data (a few slots at most): it hovers, or where there is
no hover it keeps moving within range (off and back with range 0), as greedy dwells. Every move
is checked against the safety mask; a masked move turns the macro into a trip home. The env and the planner run the
very same object, so what was trained is what is served.

With ``switch_below`` h (a model's ``run.macro_switch``; None: never), a relay macro on its way
ends early, so that the planner decides again, once lookahead values heading for that relay now
at less than (1 - h) of its best plan (``LookaheadPlanner.plan_values``): a burst elsewhere, or
waiting on the pad, has become much better. Below that threshold the macro keeps its commitment,
which is what spares it lookahead's slot-by-slot changes of mind. A park macro chosen with the
switch (since 2026-12-24) ends the same way after its first slot, on its way to the pad or
parked on it, once lookahead values its best plan that waits first at less than (1 - h) of its
best plan: a relay to serve now has become much better than waiting. (Without it, a park macro
that took the node away from a relay it could have served slot by slot, as lookahead does, went
to the pad and waited there twelve slots; on a slow robot that left a busy relay overflowing.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planners.dqn.encoding import PARK, move_mask
from planners.dqn.encoding_plans import best_score
from planners.lookahead import LOOKAHEAD
from planners.navigation import legal_moves, move_toward, nearest_safe_steps, steps_into_range
from simulator.moves import MOVE_ORDER, Move
from simulator.observation import Observation

PARK_SLOTS = 12
MAX_DWELL = 5
DONE_FILL = 0.05


@dataclass
class Macro:
    kind: str  # "park" or "relay"
    relay_id: int | None = None
    slots: int = 0
    dwell: int = 0
    parked: int = 0
    stepped_off: bool = False
    homing: bool = False
    switch_below: float | None = None

    def _open(self, obs: Observation, mv: Move, mask: np.ndarray | None = None) -> bool:
        mask = move_mask(obs) if mask is None else mask
        return bool(mask[MOVE_ORDER.index(mv)])

    def _home(self, obs: Observation) -> Move | None:
        x, y = obs.position
        if [x, y] in obs.safe_spots:
            return None
        _, cell = nearest_safe_steps(x, y, obs)
        return move_toward(obs, cell[0], cell[1], 0.0)

    def _switched(self, obs: Observation, i: int | None) -> bool:
        """Does the switch end this macro now (never on its first slot)? i: its relay's column, None
        for a park macro (``outvalued``)."""
        return self.switch_below is not None and self.slots > 0 and outvalued(obs, i, self.switch_below)

    def next_move(self, obs: Observation) -> Move | None:
        """The next move of this macro, or None when it is over."""
        mv = self._next(obs)
        if mv is not None:
            self.slots += 1
        return mv

    def _next(self, obs: Observation) -> Move | None:
        limit = 4 * obs.grid_size + PARK_SLOTS + MAX_DWELL
        if self.slots >= limit:
            return None
        if self.homing:
            return self._home(obs)
        if self.kind == "park":
            return self._park(obs)
        return self._relay(obs)

    def _park(self, obs: Observation) -> Move | None:
        if self._switched(obs, None):
            return None
        x, y = obs.position
        if [x, y] not in obs.safe_spots:
            if self.parked or self.stepped_off:  # stepped off a pad to wait: come straight back
                return self._home(obs)
            return self._home(obs)
        if Move.hover in obs.allowed_moves:
            if self.parked < PARK_SLOTS:
                self.parked += 1
                return Move.hover
            return None
        if not self.stepped_off:
            mask = move_mask(obs)
            for mv in legal_moves(obs):
                if self._open(obs, mv, mask):
                    self.stepped_off = True
                    return mv
        return None

    def _relay(self, obs: Observation) -> Move | None:
        rel = obs.relays
        try:
            i = rel.id.index(self.relay_id)
        except ValueError:
            return None
        rx, ry = rel.x[i], rel.y[i]
        x, y = obs.position
        if steps_into_range(x, y, rx, ry, obs.range_cells) == 0:
            emptied = rel.buffered_bits[i] <= DONE_FILL * rel.capacity_bits[i]
            if self.slots > 0 and (emptied or self.dwell >= MAX_DWELL):
                return None
            # without hover a dwell slot is the move that keeps (or soonest brings back) the node
            # in range, as greedy's dwell; otherwise the macro would leave after one slot in range
            dwell = Move.hover if Move.hover in obs.allowed_moves else move_toward(obs, rx, ry, obs.range_cells)
            if self._open(obs, dwell):
                self.dwell += 1
                return dwell
            return None
        if self._switched(obs, i):
            return None
        mv = move_toward(obs, rx, ry, obs.range_cells)
        if not self._open(obs, mv):
            self.homing = True
            return self._home(obs)
        return mv


def outvalued(obs: Observation, i: int | None, h: float) -> bool:
    """Does lookahead's best plan score more than 1 / (1 - h) times its best plan that heads for
    relay column i now (or is relay i not among its candidates at all)? With i None: more than
    1 / (1 - h) times its best plan that waits first (a plan that waits scores at least 0 here)."""
    cand, now, later, _ = LOOKAHEAD.plan_values(obs)
    best = best_score(now, later)
    if not best > 0:
        return False
    if i is None:
        return float(later.max(initial=0.0)) < (1.0 - h) * best
    mine = now[cand == i]
    return not len(mine) or float(mine[0]) < (1.0 - h) * best


def macro_for(action: int, candidates: np.ndarray, obs: Observation, switch_below: float | None = None) -> Macro:
    """The macro a target-picking action names: PARK, or go collect the relay in that candidate slot."""
    if action == PARK or action - 1 >= len(candidates):
        return Macro("park", switch_below=switch_below)
    return Macro("relay", relay_id=obs.relays.id[int(candidates[action - 1])], switch_below=switch_below)
