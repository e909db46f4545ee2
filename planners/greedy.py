"""Greedy: head for the relay with the most buffered data per slot of travel that can be reached
with enough energy left to get to a safe spot afterwards; stay in range while the relay in range
still has data; otherwise go to (and wait at) the nearest safe spot, which recharges the node."""

from __future__ import annotations

from planners.base import Planner
from planners.navigation import affordable, move_toward, nearest_safe_steps, relay_in_range, trip_slots
from simulator.observation import Decision, Observation


def dwell_or_none(obs: Observation) -> Decision | None:
    """Keep collecting from the relay in range while it has data and the way home stays affordable."""
    here = relay_in_range(obs)
    if here is None or obs.relays.buffered_bits[here] <= 0:
        return None
    rx, ry = obs.relays.x[here], obs.relays.y[here]
    back, _ = nearest_safe_steps(rx, ry, obs)
    if not affordable(obs, 1 + back + int(obs.range_cells)):
        return None
    return Decision(move=move_toward(obs, rx, ry, obs.range_cells), target=[rx, ry], target_kind="relay")


def go_recharge(obs: Observation) -> Decision:
    x, y = obs.position
    _, cell = nearest_safe_steps(x, y, obs)
    return Decision(move=move_toward(obs, cell[0], cell[1], 0.0), target=list(cell), target_kind="safe_spot")


class GreedyPlanner(Planner):
    name = "greedy"
    description = "best buffered-data-per-travel-slot relay that still leaves a way to a safe spot"

    def decide(self, obs: Observation) -> Decision:
        stay = dwell_or_none(obs)
        if stay is not None:
            return stay
        rel = obs.relays
        best, best_value = None, 0.0
        for i, buffered in enumerate(rel.buffered_bits):
            if buffered <= 0:
                continue
            there, back = trip_slots(obs, i)
            value = buffered / there
            if value > best_value and affordable(obs, there + back):
                best, best_value = i, value
        if best is None:
            return go_recharge(obs)
        tx, ty = rel.x[best], rel.y[best]
        return Decision(move=move_toward(obs, tx, ty, obs.range_cells), target=[tx, ty], target_kind="relay")
