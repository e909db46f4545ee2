"""Greedy: head for the relay with the most buffered data per slot of travel that can be reached
with enough energy left to get to a safe spot afterwards; stay in range while the relay in range
still has data; otherwise go to (and wait at) the nearest safe spot, which recharges the node."""

from __future__ import annotations

from planners.base import Planner
from planners.navigation import (
    affordable,
    collect_slots,
    head_for_relay,
    heading_to,
    layout,
    nearest_safe_steps,
    reduction_table,
    relay_in_range,
    slot_energy,
)
from simulator.observation import Decision, Observation


def dwell_or_none(obs: Observation) -> Decision | None:
    """Keep collecting from the relay in range while it has data and the way home stays affordable."""
    geo = layout(obs)
    here = relay_in_range(obs, geo)
    if here is None or obs.relays.buffered_bits[here] <= 0:
        return None
    # Without hover a dwell slot is a move: it may end one step further from home than the relay.
    if not affordable(obs, collect_slots(obs) + geo.back[here]):
        return None
    return head_for_relay(obs, here)


def go_recharge(obs: Observation) -> Decision:
    x, y = obs.position
    _, cell = nearest_safe_steps(x, y, obs)
    return heading_to(obs, cell[0], cell[1], 0.0, "safe_spot")


class GreedyPlanner(Planner):
    name = "greedy"
    description = "best buffered-data-per-travel-slot relay that still leaves a way to a safe spot"

    def decide(self, obs: Observation) -> Decision:
        stay = dwell_or_none(obs)
        if stay is not None:
            return stay
        rel = obs.relays
        x, y = obs.position
        big, table = reduction_table(obs.range_cells)
        per_slot = slot_energy(obs)
        spare = obs.energy_j - 1e-6 * obs.battery_j  # as in navigation.affordable
        fewest = collect_slots(obs)
        best, best_value = None, 0.0
        for i, (buffered, rx, ry, back) in enumerate(zip(rel.buffered_bits, rel.x, rel.y, layout(obs).back)):
            if buffered <= 0:
                continue
            dx, dy = abs(x - rx), abs(y - ry)
            there = dx + dy - table[dx if dx < big else big][dy if dy < big else big]
            value = buffered / (there if there > 1 else 1)
            if value > best_value and ((there if there > fewest else fewest) + back) * per_slot < spare:
                best, best_value = i, value
        if best is None:
            return go_recharge(obs)
        return head_for_relay(obs, best)
