"""The SimPy model: relays fed by IoT traffic, and the mobile node's slot-by-slot process.

Slot semantics (one decision = one slot of ``cell_m / speed`` seconds):

1. At the slot's start the relays are brought up to ``now`` and an Observation is built.
2. The planner answers a Move. A move off the grid is refused: the node stays, pays the move's
   energy, and the trace marks the slot ``refused``.
3. After the slot's duration the node is at its new cell and collects, at the link rate for one
   slot, from the relay in range that buffers the most data (ties: lowest relay id). Receiving
   costs ``rx_j_per_bit``; the relay's transmission is charged to the relay (first-order radio).
4. The slot's reward follows DESIGN.md section 1 from the bits collected and the energy used.
5. Energy at zero outside a safe spot ends the episode as a depletion failure (``r_finish``).
   Ending a slot on a safe spot below ``recharge_below`` of capacity recharges to full at
   ``recharge_power_w``, which takes simulated time (cut at the horizon).

The model runs either with an in-process planner (``run``) or driven from outside one decision at
a time (``begin``/``step``, used by the Gymnasium env): the process then waits on a SimPy event
that ``step`` triggers with the move.
"""

from __future__ import annotations

import math
from typing import Callable, Protocol

import numpy as np
import simpy

from simulator.energy import hover_energy_j, move_energy_j, park_energy_j, tx_energy_j
from simulator.grid import cells_in_range
from simulator.moves import Move
from simulator.observation import Observation
from simulator.observing import Observing
from simulator.relays import RelayBank
from simulator.scenario import Scenario
from simulator.trace import Trace
from simulator.traffic import TrafficPlan, build_traffic

EPS = 1e-9
_EMPTY: frozenset[int] = frozenset()


class Actor(Protocol):
    def act(self, observation: Observation) -> Move: ...


class PlannerMoveError(ValueError):
    """The planner answered a move the scenario does not allow."""


class Simulation(Observing):
    def __init__(
        self,
        scenario: Scenario,
        planner: Actor | None = None,
        *,
        env: simpy.Environment | None = None,
        plan: TrafficPlan | None = None,
        start_s: float = 0.0,
        stop_s: float | None = None,
        record: bool = True,
        on_slot: Callable[[Simulation], None] | None = None,
    ):
        self.scenario = s = scenario
        self.planner = planner
        self._decides = callable(getattr(planner, "decide", None))  # a Planner: its Decision names its target
        self._target: list[int] | None = None
        self.env = env or simpy.Environment()
        self.plan = plan or build_traffic(scenario)
        self.bank = RelayBank(self.plan, step_s=s.slot_s)
        self.record = record
        self.on_slot = on_slot
        self.start_s = start_s
        self.stop_s = s.horizon_s if stop_s is None else min(stop_s, s.horizon_s)

        self.grid = s.grid.size
        self.slot_s = s.slot_s
        self.move_j = move_energy_j(s)
        self.hover_j = hover_energy_j(s)
        self.park_j = park_energy_j(s)
        self.rx_j_per_bit = s.mobile.rx_j_per_bit
        self.budget_bits = int(s.link.rate_bps * self.slot_s)
        self.allowed = frozenset(s.moves)
        self._cell_m = float(s.grid.cell_m)
        self._altitude2 = float(s.mobile.platform.altitude_m) ** 2
        self.safe = {tuple(c) for c in s.safe_spots}
        self.reward_cfg = r = s.reward
        # the reward's constants, read once (a pydantic attribute read costs ~80 ns, every slot)
        self._reward_table = (r.data_threshold_bits, r.energy_threshold_j, r.r_ed, r.r_sd, r.r_ee, r.r_ne, r.r_move)
        self._recharge_level = s.mobile.recharge_below * s.mobile.battery_j - EPS
        # move -> _finish_slot's move argument; a str equal to a move's name works as well
        self._move_info = {}
        for mv in s.moves:
            hover = mv is Move.hover  # (reading an Enum member costs ~0.5 us: done once, here)
            info = (mv.value, *mv.delta, self.hover_j if hover else self.move_j, hover)
            self._move_info[mv] = self._move_info[mv.value] = info

        k = self.bank.count
        self.relay_cells = np.array([r.cell for r in self.plan.relays], dtype=np.int64).reshape(k, 2)
        self.active_from = np.array([r.active_from_s for r in self.plan.relays])
        self._relay_xy = self.relay_cells.tolist()  # Python ints: no NumPy scalars in a slot's arithmetic
        self._in_range_sets = cells_in_range(self._relay_xy, self.grid, s.link.range_cells)
        self._active_idx = np.flatnonzero(self.active_from <= 0.0)
        self._some_inactive = len(self._active_idx) < k
        self._next_activation = self._upcoming_activation(0.0)

        self.position = tuple(s.mobile.start)
        self.energy_j = float(s.mobile.battery_j)
        self.energy_used_j = 0.0
        self.distance_m = 0.0
        self.recharges = 0
        self.recharge_time_s = 0.0
        self.slots = 0
        self.refused_moves = 0
        self._charging = False
        self.total_reward = 0.0
        self.depleted = False
        self.done = False
        self.end_time_s: float | None = None
        self.visits = [0] * k  # per relay (Python ints: a NumPy scalar's += costs ~0.15 us)
        self.collections = [0] * k
        self.last_collected = [None] * k
        self.last_visited = [None] * k
        self.relay_tx_j = 0.0
        self.mobile_rx_j = 0.0
        self._in_range_now: frozenset[int] = frozenset()
        self.trace = Trace(k, int(self.bank.capacity_bits.max()) if k else 0)
        self._buffered = self.bank.buffered  # the bank's list, updated in place
        self.last_reward = 0.0
        self.last_bits = 0

        self._ready: simpy.Event | None = None
        self._decision: simpy.Event | None = None
        self.pending: Observation | None = None
        self.process = self.env.process(self._mobile())
        self._static_columns: tuple | None = None
        # the relays' columns but buffered_bits, while none of them changes (None: to be made)
        self._relay_values: dict | None = None
        self._columns_shown: dict | None = None  # those in the Observation _observe_into sets in place
        self._obs_constants = {  # the Observation's fields that do not change during an episode
            "grid_size": self.grid, "cell_m": float(s.grid.cell_m), "horizon_s": float(s.horizon_s),
            "slot_s": self.slot_s, "battery_j": float(s.mobile.battery_j), "move_energy_j": self.move_j,
            "hover_energy_j": self.hover_j, "park_energy_j": self.park_j, "rx_j_per_bit": float(self.rx_j_per_bit),
            "link_rate_bps": float(s.link.rate_bps), "range_cells": float(s.link.range_cells),
            "recharge_below": float(s.mobile.recharge_below), "safe_spots": [list(c) for c in s.safe_spots],
            "allowed_moves": list(s.moves), "recharge_power_w": float(s.mobile.recharge_power_w),
            "energy_used_j": None,  # (not constant: here so that every field is in the dict; set every slot)
        }

    # --- geometry ----------------------------------------------------------------------------

    def _upcoming_activation(self, t: float) -> float:
        later = self.active_from[self.active_from > t]
        return float(later.min()) if len(later) else math.inf

    def _refresh_active(self, t: float) -> None:
        if t >= self._next_activation:
            self._active_idx = np.flatnonzero(self.active_from <= t)
            self._some_inactive = len(self._active_idx) < self.bank.count
            self._next_activation = self._upcoming_activation(t)
            self._static_columns = None
            self._relay_values = None

    # --- the mobile node's process -----------------------------------------------------------

    def _mobile(self):
        env = self.env
        if self.start_s > 0:
            yield env.timeout(self.start_s)
        self._mark_visits(env.now)
        slot_s, last_start = self.slot_s, self.stop_s + EPS
        planner, decides = self.planner, self._decides
        move_info, finish, on_slot, safe = self._move_info, self._finish_slot, self.on_slot, self.safe
        now = env.now
        # the same Observation every slot, updated in place, for a planner whose own class says it
        # keeps none (not a subclass that does not say it again, nor a decide set on the instance)
        reuse = (decides and type(planner).__dict__.get("keeps_observations") is False
                 and "decide" not in getattr(planner, "__dict__", ()))
        obs = None
        # Whether a slot fits is tested on origin + k * slot_s (one rounding), not on the running
        # sum (k roundings): 70,000 slots of 0.1 s drifted past the tolerance and lost the last one.
        origin, k = now, 1
        while origin + k * slot_s <= last_start:
            obs = self._observe_into(obs, now) if reuse else self.observe(now)
            if planner is None:
                self.pending = obs
                self._decision = env.event()
                self._ready.succeed(obs)
                move = yield self._decision
                self.pending = None
                if env.now != now:
                    now = origin = env.now
                    k = 1
            elif decides:
                decision = planner.decide(obs).__dict__  # (one field read, not two: see planners.navigation)
                move, self._target = decision["move"], decision["target"]
            else:
                move = planner.act(obs)
            info = move_info.get(move)
            if info is None:
                raise PlannerMoveError(f"planner answered {move!r}, not one of the scenario's moves {sorted(m.value for m in self.allowed)}")
            # the running sum may drift past the horizon on the last slot, which the grid lets in: it
            # then ends at the horizon (stop_s - now is exact there, and now + it is stop_s)
            step = slot_s if now + slot_s <= self.stop_s else self.stop_s - now
            yield env.timeout(step)
            now += step  # the clock's time now: a timeout ends at its start plus its delay
            finish(now, info)
            if on_slot is not None:
                on_slot(self)
            if self.done:
                break
            k += 1
            if self.energy_j < self._recharge_level and self.position in safe:
                yield from self._recharge()
                if env.now != now:
                    now = origin = env.now
                    k = 1
        self.done = True
        # Not enough time left for another slot: the episode still covers the whole window.
        self.end_time_s = env.now if self.depleted else self.stop_s
        self.bank.sync(self.end_time_s)

    def _finish_slot(self, now: float, move: tuple[str, int, int, float, bool]) -> None:
        action, dx, dy, cost, hover = move  # (one tuple: no call with *args every slot)
        position = self.position
        nx, ny = position[0] + dx, position[1] + dy
        refused = not (0 <= nx < self.grid and 0 <= ny < self.grid)
        self.slots += 1
        if hover and position in self.safe:
            # Parked on the pad, the charger powers the node: energy is used, the battery untouched
            # (but for reception, which _collect takes from the battery).
            cost = self.park_j
        else:
            dest = position if refused or hover else (nx, ny)
            energy = self.energy_j
            if cost > energy + EPS or (cost >= energy - EPS and dest not in self.safe):
                self._deplete(now, action, hover, refused)
                return
            cost = min(cost, energy)  # a move onto a safe spot may cost up to EPS more than is left
            self.energy_j = energy - cost
            if refused:
                self.refused_moves += 1
            elif not hover:
                self.position = dest
                self.distance_m += self._cell_m
                self._charging = False
        self.energy_used_j += cost
        self.bank.sync(now)
        if now >= self._next_activation:
            self._refresh_active(now)
        if self.position in self._in_range_sets:
            near = self._mark_visits(now)
            bits, served, rx_j = self._collect(now, near) if near else (0, -1, 0.0)
        else:  # out of every relay's range (most slots): _mark_visits's empty case
            self._in_range_now = _EMPTY
            bits, served, rx_j = 0, -1, 0.0
        reward = self._reward(bits, cost + rx_j, hover)
        if self.energy_j <= EPS and self.position not in self.safe:
            self.energy_j = 0.0
            self.depleted = self.done = True
            reward += self.reward_cfg.r_finish
        self._book(now, action, refused, bits, served, reward)

    def _deplete(self, now: float, action: str, hover: bool, refused: bool) -> None:
        """The battery runs out during this slot, away from a safe spot."""
        self.bank.sync(now)  # so that the slot's trace row shows the buffers at its time
        used = self.energy_j
        self.energy_used_j += used
        self.energy_j = 0.0
        self.depleted = self.done = True
        self.refused_moves += int(refused)
        self._book(now, action, refused, 0, -1, self._reward(0, used, hover) + self.reward_cfg.r_finish)

    def _book(self, now: float, action: str, refused: bool, bits: int, served: int, reward: float) -> None:
        self.total_reward += reward
        self.last_reward, self.last_bits = reward, bits
        if self.record:
            x, y = self.position
            tx, ty = (-1, -1) if self._target is None else self._target
            self.trace.append((now, x, y, action, refused, self.energy_j, bits, served, reward, tx, ty), self._buffered)

    def _collect(self, now: float, near: frozenset[int]) -> tuple[int, int, float]:
        """Collect from the fullest relay in range; the battery pays the reception, also while
        parked (the pad then tops it up: docs/model.md, "Parking")."""
        buffered = self.bank.buffered
        if len(near) == 1:
            (k,) = near
        else:
            k = max(near, key=lambda r: (buffered[r], -r))
        if buffered[k] == 0:
            return 0, -1, 0.0
        budget = self.budget_bits
        if self.rx_j_per_bit > 0:
            budget = min(budget, int(self.energy_j / self.rx_j_per_bit))
        bits = self.bank.collect(k, budget, now)
        if bits == 0:
            return 0, -1, 0.0
        rx_j = bits * self.rx_j_per_bit
        self.energy_j = max(0.0, self.energy_j - rx_j)
        self.energy_used_j += rx_j
        self.mobile_rx_j += rx_j
        self.relay_tx_j += tx_energy_j(self.scenario.radio, bits, self._relay_distance2_m2(k))
        self.collections[k] += 1
        self.last_collected[k] = float(now)
        self._relay_values = None
        return bits, k, rx_j

    def _relay_distance2_m2(self, k: int) -> float:
        cell = self._cell_m
        rx, ry = self._relay_xy[k]
        dx = (self.position[0] - rx) * cell
        dy = (self.position[1] - ry) * cell
        return float(dx * dx + dy * dy + self._altitude2)

    def _mark_visits(self, now: float) -> frozenset[int]:
        """Record the relays in range of the node's cell; returns them."""
        near = self._in_range_sets.get(self.position, _EMPTY)
        if self._some_inactive and near:
            near = frozenset(k for k in near if self.active_from[k] <= now)
        if near:
            for k in near:
                self.last_visited[k] = float(now)
                if k not in self._in_range_now:
                    self.visits[k] += 1
            self._relay_values = None
        self._in_range_now = near
        return near

    def _reward(self, bits: int, energy_j: float, hover: bool) -> float:
        threshold_bits, threshold_j, r_ed, r_sd, r_ee, r_ne, r_move = self._reward_table
        if bits >= threshold_bits:  # enough data
            value = r_ed if energy_j <= threshold_j else r_sd  # frugal or not
        else:
            value = r_ee if energy_j <= threshold_j else r_ne
        if bits == 0 and not hover:
            value += r_move
        return value

    def _recharge(self):
        mob = self.scenario.mobile
        duration = min((mob.battery_j - self.energy_j) / mob.recharge_power_w, self.stop_s - self.env.now)
        if duration <= 0:
            return
        yield self.env.timeout(duration)
        self.energy_j = min(mob.battery_j, self.energy_j + duration * mob.recharge_power_w)
        if not self._charging:  # topping up while parked continues the same charging session
            self.recharges += 1
            self._charging = True
        self.recharge_time_s += duration
        if self.record:
            self.bank.sync(self.env.now)  # the row shows the buffers at its own time (exact, idempotent)
            x, y = self.position
            self.trace.append((float(self.env.now), x, y, "recharge", False, self.energy_j, 0, -1, 0.0, -1, -1), self._buffered)

    # --- driving -----------------------------------------------------------------------------

    def run(self) -> Simulation:
        """Run to the end with the in-process planner."""
        if self.planner is None:
            raise ValueError("run() needs a planner; use begin()/step() to drive the model")
        self.env.run(until=self.process)
        return self

    def begin(self) -> Observation | None:
        """Advance to the first decision; returns its observation (None if there is none)."""
        return self._advance()

    def step(self, move: Move) -> Observation | None:
        """Answer the pending decision and advance to the next one (None when the episode ends)."""
        if self._decision is None or self._decision.triggered:
            raise RuntimeError("no decision is pending")
        self._decision.succeed(Move(move))
        return self._advance()

    def _advance(self) -> Observation | None:
        self._ready = self.env.event()
        if not self.process.triggered:
            self.env.run(until=simpy.AnyOf(self.env, [self._ready, self.process]))
        return self.pending if not self.done else None
