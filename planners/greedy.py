"""Greedy: head for the relay with the most buffered data per slot of travel that can be reached
with enough energy left to get to a safe spot afterwards; stay in range while the relay in range
still has data; otherwise go to (and wait at) the nearest safe spot, which recharges the node."""

from __future__ import annotations

import numpy as np

from planners.base import Planner
from planners.navigation import (
    VECTOR_MIN_RELAYS,
    Layout,
    affordable,
    head_for_relay,
    heading_to,
    layout,
    nearest_safe_steps,
    relay_in_range,
    trip_arrays,
    trips_from,
)
from simulator.observation import Decision, Observation


def dwell_or_none(obs: Observation, geo: Layout | None = None) -> Decision | None:
    """Keep collecting from the relay in range while it has data and the way home stays affordable."""
    geo = geo or layout(obs)
    here = relay_in_range(obs, geo)
    if here is None or obs.relays.buffered_bits[here] <= 0:
        return None
    # Without hover a dwell slot is a move: it may end one step further from home than the relay.
    if not affordable(obs, geo.fewest + geo.back[here], geo.slot_energy):
        return None
    return head_for_relay(obs, here, geo)


def go_recharge(obs: Observation) -> Decision:
    x, y = obs.position
    _, cell = nearest_safe_steps(x, y, obs)
    return heading_to(obs, cell[0], cell[1], 0.0, "safe_spot")


def best_relay(obs: Observation, geo: Layout | None = None) -> int | None:
    """The relay (column index) with the most buffered bits per slot of the way into its range
    (at least one slot) among those whose trip and way back to a safe spot leave energy to spare;
    ties: the lowest index. None when no relay with data qualifies."""
    geo = geo or layout(obs)
    per_slot = geo.slot_energy  # slot_energy(obs), computed once per layout
    spare = obs.energy_j - 1e-6 * obs.battery_j  # as in navigation.affordable
    buffered = obs.relays.buffered_bits
    if len(buffered) >= VECTOR_MIN_RELAYS:
        steps, need = trip_arrays(obs, geo)
        bits = np.asarray(buffered, dtype=np.float64)
        value = bits / np.maximum(steps, 1)
        ok = (bits > 0) & (value > 0.0) & (need * per_slot < spare)
        if not ok.any():
            return None
        return int(np.argmax(np.where(ok, value, -np.inf)))  # the first of the best, as the loop below
    steps, need = trips_from(obs, geo)
    best, best_value = None, 0.0
    for i, bits in enumerate(buffered):
        if bits > 0:
            there = steps[i]
            value = bits / (there if there > 1 else 1)
            if value > best_value and need[i] * per_slot < spare:
                best, best_value = i, value
    return best


class GreedyPlanner(Planner):
    name = "greedy"
    description = "best buffered-data-per-travel-slot relay that still leaves a way to a safe spot"

    def decide(self, obs: Observation) -> Decision:
        geo = layout(obs)
        stay = dwell_or_none(obs, geo)
        if stay is not None:
            return stay
        best = best_relay(obs, geo)
        if best is None:
            return go_recharge(obs)
        return head_for_relay(obs, best, geo)
