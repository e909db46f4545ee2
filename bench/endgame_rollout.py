"""An experiment, not a shipped planner: an end game by rollouts, in front of any planner.

    python bench/endgame_rollout.py --base dqn-target --files scenarios/paper.yaml --seeds 50
    python bench/endgame_rollout.py --base dqn-target --worlds 48 --world-seeds 1 --margin 0.001
    python bench/endgame_rollout.py --base dqn-target --worlds 50 --family test --margin 0.001
    python bench/endgame_rollout.py --base lookahead --files scenarios/paper.yaml --seeds 50 --oracle

In the last ``--window`` (100) slots of the horizon every legal move is tried: one slot of it,
then the rollout policy (``--rollout``, lookahead) to the horizon; the move whose rollout ends
with the best bits per joule of the whole episode is played, the base planner's own move unless
another one beats it by more than ``--margin`` (relative). Outside the window the base planner
plays alone.

- The rollout model is a fluid one built from the Observation: each relay fills at an estimated
  rate (its buffer over the time since its last collection once that is 10 slots or more, else
  its long-run mean), capped at its capacity; moves, hover and parking cost what the Observation
  says; a slot in range collects up to the link's budget from the fullest relay in range; a
  slot ending on a safe spot below the recharge level recharges at the charger's power, cut at
  the horizon. Two numbers it needs are not in the Observation (DESIGN.md section 2): the
  charger's power and the energy used so far (the episode's bits per joule is the objective).
  The experiment reads both from the scenario and the simulation; a shipped planner would need
  them as Observation fields.
- ``--oracle`` replaces the model by the simulator itself (the episode replayed from its start
  with the moves so far, so the rollouts see the traffic that will really come): an upper bound
  on what an end game by one-move rollouts of that policy can gain.

Prints one JSON line: per file (or for the world family) the base's and the end game's mean
bits/J and collection ratio, depletions, the paired difference in bits/J with its 95% CI
(normal), and the mean relative difference with its bootstrap 2.5% point (as ``floor --pooled``).
Results: docs/dqn.md, "An end game by rollouts".
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from planners.navigation import decision, legal_moves  # noqa: E402
from planners.registry import make_planner  # noqa: E402
from simulator.grid import cells_in_range  # noqa: E402
from simulator.metrics import episode_metrics  # noqa: E402
from simulator.model import Simulation  # noqa: E402
from simulator.moves import Move  # noqa: E402
from simulator.observation import Observation, RelayTable, trusted  # noqa: E402
from simulator.scenario import Scenario, load_scenario  # noqa: E402

EPS = 1e-9
RECENT_SLOTS = 10


def estimated_rates(obs: Observation) -> list[float]:
    rel, now, slot = obs.relays, obs.time_s, obs.slot_s
    rates = []
    for b, c, last in zip(rel.buffered_bits, rel.collected_bits, rel.last_collected_s):
        recent = last is not None and now - last >= RECENT_SLOTS * slot
        rates.append(b / (now - last) if recent else (b + c) / max(now, slot))
    return rates


class FluidModel:
    """The episode from ``obs`` on, relays filling at constant estimated rates."""

    def __init__(self, obs: Observation, power_w: float, energy_used_j: float):
        self.obs, self.power_w, self.e0 = obs, power_w, energy_used_j
        self.b0 = float(sum(obs.relays.collected_bits))
        self.rates = estimated_rates(obs)
        cells = [[x, y] for x, y in zip(obs.relays.x, obs.relays.y)]
        self.in_range = cells_in_range(cells, obs.grid_size, obs.range_cells)

    def value(self, first: Move, policy) -> float:
        """The episode's bits per joule after ``first`` and then ``policy`` to the horizon."""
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
        while True:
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
                return float("-inf")
            used += cost
            t += step
            self._fill(buf, cap, step)
            near = self.in_range.get(pos)
            if near:
                k = max(near, key=lambda r: (buf[r], -r))
                got = min(budget, buf[k])
                if got > 0:
                    buf[k] -= got
                    collected[k] += got
                    last[k] = t
                    bits += got
                    energy -= got * obs.rx_j_per_bit
                    used += got * obs.rx_j_per_bit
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
            values = dict(obs.__dict__, time_s=t, position=list(pos), energy_j=energy, relays=trusted(RelayTable, relays))
            move = policy.decide(trusted(Observation, values)).move
        return bits / max(used, 1e-12)

    def _fill(self, buf: list[float], cap: list[float], dt: float) -> None:
        for i, r in enumerate(self.rates):
            buf[i] = min(cap[i], buf[i] + r * dt)


class OracleModel:
    """The simulator itself: the episode replayed from its start, then the candidate and ``policy``."""

    def __init__(self, scenario: Scenario, moves: list[Move]):
        self.scenario, self.moves = scenario, moves

    def value(self, first: Move, policy) -> float:
        sim = Simulation(self.scenario, None, record=False)
        obs = sim.begin()
        for mv in self.moves:
            obs = sim.step(mv)
        obs = sim.step(first)
        if hasattr(policy, "reset"):
            policy.reset()
        while obs is not None:
            obs = sim.step(policy.decide(obs).move)
        return episode_metrics(sim)["bits_per_joule"]


class EndGame:
    """``base`` outside the window; inside it, the legal move whose rollout scores best."""

    keeps_observations = True

    def __init__(self, scenario: Scenario, base: str, rollout: str, window: int, margin: float, oracle: bool):
        self.scenario, self.window, self.margin, self.oracle = scenario, window, margin, oracle
        self.base, self.rollout = make_planner(base), make_planner(rollout)
        self.sim: Simulation | None = None
        self.moves: list[Move] = []

    def reset(self, seed: int | None = None) -> None:
        self.moves = []
        if hasattr(self.base, "reset"):
            self.base.reset(seed=seed)

    def decide(self, obs: Observation):
        d = self.base.decide(obs)
        if obs.horizon_s - obs.time_s <= self.window * obs.slot_s:
            if self.oracle:
                model = OracleModel(self.scenario, self.moves)
            else:
                model = FluidModel(obs, self.scenario.mobile.recharge_power_w, self.sim.energy_used_j)
            own = Move(d.move)
            best, best_v = own, model.value(own, self.rollout)
            for mv in legal_moves(obs):
                if mv != own:
                    v = model.value(mv, self.rollout)
                    if v > best_v * (1 + self.margin) + 1e-12:
                        best, best_v = mv, v
            if best != own:
                d = decision(best)
        self.moves.append(Move(d.move))
        return d


def episode(job: tuple) -> tuple:
    path, seed, base, args = job
    s = load_scenario(path).with_seed(seed)
    out = []
    for end_game in (False, True):
        planner = EndGame(s, base, args["rollout"], args["window"], args["margin"], args["oracle"]) if end_game else make_planner(base)
        if hasattr(planner, "reset"):
            planner.reset(seed=s.seed)
        sim = Simulation(s, planner, record=False)
        if end_game:
            planner.sim = sim
        m = episode_metrics(sim.run())
        out.append((m["bits_per_joule"], m["collection_ratio"], bool(m["depleted"])))
    return path, seed, out


def summary(rows: list[tuple]) -> dict:
    base = np.array([r[2][0] for r in rows], dtype=float)
    end = np.array([r[2][1] for r in rows], dtype=float)
    diff = end[:, 0] - base[:, 0]
    rel = end[:, 0] / np.maximum(base[:, 0], 1e-12) - 1
    se = diff.std(ddof=1) / np.sqrt(len(diff)) if len(diff) > 1 else float("nan")
    boot = np.random.default_rng(0).choice(rel, (2000, len(rel))).mean(axis=1)
    return {
        "episodes": len(rows),
        "base": {"bits_per_joule": round(base[:, 0].mean(), 3), "collection": round(base[:, 1].mean(), 4), "depletions": int(base[:, 2].sum())},
        "end_game": {"bits_per_joule": round(end[:, 0].mean(), 3), "collection": round(end[:, 1].mean(), 4), "depletions": int(end[:, 2].sum())},
        "diff_bits_per_joule": round(diff.mean(), 3), "diff_ci": [round(diff.mean() - 1.96 * se, 3), round(diff.mean() + 1.96 * se, 3)],
        "relative": round(rel.mean(), 5), "relative_ci_low": round(float(np.percentile(boot, 2.5)), 5),
        "changed": int(np.sum(np.abs(diff) > 1e-9)),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--base", default="dqn-target")
    p.add_argument("--rollout", default="lookahead")
    p.add_argument("--window", type=int, default=100, help="slots before the horizon where the end game plays")
    p.add_argument("--margin", type=float, default=0.0, help="relative gain another move needs over the base's")
    p.add_argument("--oracle", action="store_true", help="roll out in the simulator itself (hindsight of the traffic)")
    p.add_argument("--files", default="", help="comma-separated scenario files, each on --seeds seeds 1..N")
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--worlds", type=int, default=0, help="the first N worlds of --family (24 h)")
    p.add_argument("--family", default="validation", choices=["validation", "test"], help="the selector, or the report's family")
    p.add_argument("--world-seeds", type=int, default=1, help="paired seeds per world (its seed + 0, 1, ...)")
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args()
    opts = {k: getattr(args, k) for k in ("rollout", "window", "margin", "oracle")}
    jobs = [(f, seed, args.base, opts) for f in args.files.split(",") if f for seed in range(1, args.seeds + 1)]
    with tempfile.TemporaryDirectory(prefix="endgame-worlds-") as tmp:
        if args.worlds:
            from planners.dqn.worlds import world_family

            for w in world_family(args.family, args.worlds):
                (Path(tmp) / f"{w.name}.yaml").write_text(json.dumps(w.model_dump(mode="json")))
                jobs += [(str(Path(tmp) / f"{w.name}.yaml"), w.seed + k, args.base, opts) for k in range(args.world_seeds)]
        with ProcessPoolExecutor(args.workers) as pool:
            rows = list(pool.map(episode, jobs))
    report = {"settings": {"base": args.base, **opts}}
    for f in [f for f in args.files.split(",") if f]:
        report[f] = summary([r for r in rows if r[0] == f])
    if args.worlds:
        report[args.family] = summary([r for r in rows if "endgame-worlds-" in r[0]])
    print(json.dumps(report))


if __name__ == "__main__":
    main()
