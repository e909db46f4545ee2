"""An end game by rollouts, in front of a planner: the last slots of the horizon planned to its end.

Near the horizon the data still buffered when time runs out is lost to the episode, and which
relay a planner happens to be visiting then is close to chance (docs/dqn.md, "What decides
paper.yaml"). In the last ``window`` slots ``EndGame.better_move`` tries every legal move: one slot
of it, then ``rollout`` (lookahead) to the horizon in a fluid model of the episode; the move whose
rollout ends with the best bits per joule of the whole episode is played, the planner's own move
unless another one beats it by more than ``margin`` (relative) and, with ``keep_bits`` (the
default), collects at least as many bits by the horizon: the end game may not trade data for
energy on its model's word (its inflow estimates are wrong where traffic changes: docs/dqn.md,
"The end game").

The fluid model is built from the Observation alone:

- each relay fills at an estimated rate: its buffer over the time since its last collection once
  that is ``RECENT_SLOTS`` slots or more, else its long-run mean (buffered plus collected over the
  time so far); capped at its capacity;
- moves, hover and parking cost what the Observation says; a slot in range collects up to the
  link's budget of a slot from the fullest relay in range, at ``rx_j_per_bit``;
- a slot ending on a safe spot below the recharge level recharges at ``recharge_power_w``, cut at
  the horizon;
- reception takes its energy from the battery and stops when it is empty, as in the simulator;
- a rollout that would run the battery out, or reach a cell that no allowed move leaves, scores
  minus infinity.

It needs two Observation fields a client may leave out, ``recharge_power_w`` and ``energy_used_j``
(the objective is the whole episode's bits per joule). Without them, or with more relays than
``MAX_RELAYS``, there is no end game and the planner's own move is played.

The work is bounded by the Observation: at most (legal moves) x ``window`` decisions of
``rollout`` for one decision (5 x 100 lookahead decisions at ``MAX_RELAYS`` relays at most).
Deterministic: no clock, no random draw.
"""

from __future__ import annotations

import math

from planners.lookahead import LookaheadPlanner
from planners.navigation import decision, legal_moves
from simulator.grid import cells_in_range
from simulator.moves import Move
from simulator.observation import Decision, Observation, RelayTable, trusted

WINDOW_SLOTS = 100
MARGIN = 0.001  # chosen on the generated validation worlds (docs/dqn.md, "An end game by rollouts")
MAX_RELAYS = 64  # K of the training worlds (<= 60) and a bound on the rollouts' cost (0.1-0.3 s at 64)
RECENT_SLOTS = 10
KEEP_BITS = True  # a move better per joule that collects fewer bits (predicted) is not played (docs/dqn.md)
EPS = 1e-9
FAILED = (float("-inf"), float("-inf"))


def estimated_rates(obs: Observation) -> list[float]:
    """Each relay's inflow in bits/s as the fluid model assumes it."""
    rel, now, slot = obs.relays, obs.time_s, obs.slot_s
    rates = []
    for b, c, last in zip(rel.buffered_bits, rel.collected_bits, rel.last_collected_s):
        recent = last is not None and now - last >= RECENT_SLOTS * slot
        rates.append(b / (now - last) if recent else (b + c) / max(now, slot))
    return rates


def has_model_inputs(obs: Observation, max_relays: int = MAX_RELAYS) -> bool:
    """True when the fluid model can be built from ``obs``: the two optional fields are given and
    there are no more than ``max_relays`` relays."""
    return obs.recharge_power_w is not None and obs.energy_used_j is not None and len(obs.relays) <= max_relays


def near_horizon(obs: Observation, window: int = WINDOW_SLOTS) -> bool:
    """True when ``obs`` is in the last ``window`` slots of its horizon."""
    return obs.horizon_s - obs.time_s <= window * obs.slot_s


def plays_end_game(obs: Observation, window: int = WINDOW_SLOTS, max_relays: int = MAX_RELAYS) -> bool:
    """True when an end game of ``window`` slots runs its rollouts for ``obs`` (the rule the service
    bounds per request, and that a client reads from GET /v1/planners to split its batches)."""
    return near_horizon(obs, window) and has_model_inputs(obs, max_relays)


class FluidModel:
    """The episode from ``obs`` on, relays filling at constant estimated rates."""

    def __init__(self, obs: Observation):
        if obs.recharge_power_w is None or obs.energy_used_j is None:
            raise ValueError("the fluid model needs the Observation's recharge_power_w and energy_used_j")
        self.obs, self.power_w, self.e0 = obs, obs.recharge_power_w, obs.energy_used_j
        self.b0 = float(sum(obs.relays.collected_bits))
        self.rates = estimated_rates(obs)
        cells = [[x, y] for x, y in zip(obs.relays.x, obs.relays.y)]
        self.in_range = cells_in_range(cells, obs.grid_size, obs.range_cells)

    def value(self, first: Move, policy) -> float:
        """The episode's bits per joule after ``first`` and then ``policy`` to the horizon."""
        return self.outcome(first, policy)[0]

    def outcome(self, first: Move, policy) -> tuple[float, float]:
        """The episode's bits per joule and bits collected after ``first`` and then ``policy`` to the
        horizon; minus infinity for both when the rollout fails."""
        obs = self.obs
        horizon, slot = obs.horizon_s, obs.slot_s
        rel = obs.relays
        buf, cap = list(rel.buffered_bits), rel.capacity_bits
        collected, last = list(rel.collected_bits), list(rel.last_collected_s)
        t, pos, energy = obs.time_s, tuple(obs.position), obs.energy_j
        safe = {tuple(s) for s in obs.safe_spots}
        budget = obs.link_rate_bps * slot
        level = obs.recharge_below * obs.battery_j - EPS
        bits, used = self.b0, self.e0
        if hasattr(policy, "reset"):
            policy.reset()
        move = first
        # one more slot than the horizon holds, so float times (a slot below the clock's resolution,
        # from a client) cannot keep it going
        for _ in range(math.ceil(max(horizon - t, 0.0) / slot) + 1):
            mv = Move(move)
            step = slot if t + slot <= horizon else horizon - t
            if mv is Move.hover:
                cost = obs.park_energy_j if pos in safe else obs.hover_energy_j
                energy -= 0.0 if pos in safe else cost
            else:
                cost = obs.move_energy_j
                pos = (pos[0] + mv.delta[0], pos[1] + mv.delta[1])
                energy -= cost
            if energy < -EPS or (energy <= EPS and pos not in safe):
                return FAILED
            used += cost
            t += step
            self._fill(buf, cap, step)
            near = self.in_range.get(pos)
            if near:
                k = max(near, key=lambda r: (buf[r], -r))
                got = min(budget, buf[k])
                if obs.rx_j_per_bit > 0:  # the battery pays the reception, as in the simulator
                    got = min(got, energy / obs.rx_j_per_bit)
                if got > 0:
                    buf[k] -= got
                    collected[k] += got
                    last[k] = t
                    bits += got
                    energy = max(0.0, energy - got * obs.rx_j_per_bit)
                    used += got * obs.rx_j_per_bit
                    if energy <= EPS and pos not in safe:
                        return FAILED
            if t + slot > horizon + EPS:
                break
            if energy < level and pos in safe:
                charge = min((obs.battery_j - energy) / self.power_w, horizon - t)
                self._fill(buf, cap, charge)
                energy = min(obs.battery_j, energy + charge * self.power_w)
                t += charge
                if t + slot > horizon + EPS:
                    break
            relays = dict(rel.__dict__, buffered_bits=list(buf), collected_bits=list(collected), last_collected_s=list(last))
            values = dict(obs.__dict__, time_s=t, position=list(pos), energy_j=energy, energy_used_j=used,
                          relays=trusted(RelayTable, relays))
            here = trusted(Observation, values)
            if not legal_moves(here):  # a corner no allowed move leaves (allowed_moves ["north"]): a dead end
                return FAILED
            move = policy.decide(here).move
            if move is None:
                return FAILED
        return bits / max(used, 1e-12), bits

    def _fill(self, buf: list[float], cap: list[float], dt: float) -> None:
        for i, r in enumerate(self.rates):
            buf[i] = min(cap[i], buf[i] + r * dt)


class EndGame:
    """The end game of one planner: ``better_move`` says when another move beats the planner's own."""

    def __init__(self, window: int = WINDOW_SLOTS, margin: float = MARGIN, rollout=None, keep_bits: bool = KEEP_BITS):
        self.window, self.margin, self.max_relays, self.keep_bits = window, margin, MAX_RELAYS, keep_bits
        self.rollout = rollout if rollout is not None else LookaheadPlanner()

    def in_window(self, obs: Observation) -> bool:
        return near_horizon(obs, self.window)

    def plays(self, obs: Observation) -> bool:
        """True when ``better_move`` runs its rollouts for ``obs`` (the service bounds how many a request has)."""
        return plays_end_game(obs, self.window, self.max_relays)

    def better_move(self, obs: Observation, own: Move, model=None) -> Move | None:
        """The legal move whose rollout beats ``own``'s by more than the margin (the best such), or
        None: ``own`` stands, also outside the window and without the fluid model's inputs.
        ``model``: another model of the episode (the bench's oracle), with ``outcome(first, policy)``."""
        if model is None:
            if not self.plays(obs):
                return None
            model = FluidModel(obs)
        elif not self.in_window(obs):
            return None
        own = Move(own)
        best, (best_v, own_bits) = own, model.outcome(own, self.rollout)
        for mv in legal_moves(obs):
            if mv != own:
                v, bits = model.outcome(mv, self.rollout)
                if v > best_v * (1 + self.margin) + 1e-12 and (not self.keep_bits or bits >= own_bits):
                    best, best_v = mv, v
        return None if best == own else best

    def decide(self, obs: Observation, d: Decision, model=None) -> Decision:
        """``d``, or a Decision for ``better_move``'s move when there is one (it has no target)."""
        better = self.better_move(obs, d.move, model)
        return d if better is None else decision(better)


class LookaheadEndGamePlanner(LookaheadPlanner):
    """``lookahead`` with the same end game in front: the search-only comparison for ``dqn-target``."""

    name = "lookahead-end-game"
    description = "lookahead, and the last 100 slots planned by rollouts of lookahead (dqn-target's end game)"

    def __init__(self, **options):
        super().__init__(**options)
        self.end_game = EndGame()

    def decide(self, obs: Observation) -> Decision:
        return self.end_game.decide(obs, super().decide(obs))
