"""Greedy: head for the relay with the most buffered data per slot of travel that can be reached
with enough energy left to get to a safe spot afterwards; stay in range while the relay in range
still has data; otherwise go to (and wait at) the nearest safe spot, which recharges the node."""

from __future__ import annotations

import numpy as np

from planners.base import Planner
from planners.navigation import (
    VECTOR_MIN_RELAYS,
    Layout,
    heading_for_relay,
    heading_to,
    layout,
    layout_of_fields,
    nearest_safe_steps,
    serving_relay,
    spares_energy,
    trip_arrays,
    trips_from_cell,
)
from simulator.observation import Decision, Observation


def dwell_or_none(obs: Observation, geo: Layout | None = None) -> Decision | None:
    """Keep collecting from the relay in range while it has data and the way home stays affordable."""
    position = obs.position
    return _dwell(geo or layout(obs), obs, obs.__dict__, (position[0], position[1]), obs.relays.buffered_bits)


def _dwell(geo: Layout, obs: Observation, fields: dict, cell: tuple[int, int], buffered: list[float]) -> Decision | None:
    here = serving_relay(geo, cell, buffered)
    if here is None or buffered[here] <= 0:
        return None
    # Without hover a dwell slot is a move: it may end one step further from home than the relay.
    if not spares_energy(fields["energy_j"], fields["battery_j"], geo.fewest + geo.back[here], geo.slot_energy):
        return None
    return heading_for_relay(geo, obs, cell, here)


def go_recharge(obs: Observation) -> Decision:
    x, y = obs.position
    _, cell = nearest_safe_steps(x, y, obs)
    return heading_to(obs, cell[0], cell[1], 0.0, "safe_spot")


def best_relay(obs: Observation, geo: Layout | None = None) -> int | None:
    """The relay (column index) with the most buffered bits per slot of the way into its range
    (at least one slot) among those whose trip and way back to a safe spot leave energy to spare;
    ties: the lowest index. None when no relay with data qualifies."""
    position = obs.position
    return _best(geo or layout(obs), obs, obs.__dict__, (position[0], position[1]), obs.relays.buffered_bits)


def _best(geo: Layout, obs: Observation, fields: dict, cell: tuple[int, int], buffered: list[float]) -> int | None:
    per_slot = geo.slot_energy  # slot_energy(obs), computed once per layout
    spare = fields["energy_j"] - 1e-6 * fields["battery_j"]  # as in navigation.spares_energy
    if len(buffered) >= VECTOR_MIN_RELAYS:
        steps, need = trip_arrays(obs, geo)
        bits = np.asarray(buffered, dtype=np.float64)
        value = bits / np.maximum(steps, 1)
        ok = (bits > 0) & (value > 0.0) & (need * per_slot < spare)
        if not ok.any():
            return None
        return int(np.argmax(np.where(ok, value, -np.inf)))  # the first of the best, as the loop below
    _, _, slots, need_j = trips_from_cell(geo, cell)
    best, best_value = None, 0.0
    for i, bits in enumerate(buffered):
        if bits > 0:
            value = bits / slots[i]
            if value > best_value and need_j[i] < spare:
                best, best_value = i, value
    return best


class GreedyPlanner(Planner):
    name = "greedy"
    description = "best buffered-data-per-travel-slot relay that still leaves a way to a safe spot"
    keeps_observations = False

    def decide(self, obs: Observation) -> Decision:
        fields = obs.__dict__  # each field read once (planners.navigation's note on reading fields)
        relay_fields = fields["relays"].__dict__
        geo = layout_of_fields(obs, fields, relay_fields)
        position = fields["position"]
        cell = (position[0], position[1])
        buffered = relay_fields["buffered_bits"]
        stay = _dwell(geo, obs, fields, cell, buffered)
        if stay is not None:
            return stay
        best = _best(geo, obs, fields, cell, buffered)
        if best is None:
            return go_recharge(obs)
        return heading_for_relay(geo, obs, cell, best)
