"""Simulator speed against bare SimPy, measured in the same process.

Runs diurnal.yaml with the greedy planner (as `collector-sim run` does: trace recorded) and
large.yaml's whole simulated day, and a bare SimPy loop of timeouts. Prints a table and, as its
last line, one JSON object:

  slots_per_s               model slots per second on diurnal.yaml (greedy, best of --repeat)
  bare_simpy_events_per_s   bare SimPy timeouts per second (best of --repeat)
  slot_cost_in_bare_events  how many bare SimPy events one slot costs (floor: <= 15): the
                            geometric mean of the paired repeats' costs
  slot_cost_per_repeat      each repeat's cost: its bare rate over its slot rate, timed back to back
  slot_cost_ci95            95% interval of the geometric mean (a t interval on the logarithms)
  slot_cost_best_of_each    the best bare rate over the best slot rate (the figure before 2026-12-23)
  large_day_wall_s          wall seconds for large.yaml's simulated day, set-up included, the slower of
                            greedy's and tsp's (floor: <= 10)

The slot and bare rates are timed in process CPU time (``time.process_time``), so that other
work on a shared machine, which stretches both unevenly in wall time, does not move their
ratio; the large day is wall time. Each repeat times the bare loop and the model back to back,
so a slow spell of the machine falls on both sides of that repeat's cost (before, all the bare
runs came first and all the model runs after them: three runs of one day read 25.9, 35.3 and 27.2).

Usage: python bench/sim_speed.py [--repeat N] [--bare-events N]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import simpy

from planners import make_planner
from simulator.app.compare.stats import geometric_mean_interval
from simulator.model import Simulation
from simulator.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent


def bare_simpy_events_per_s(n: int = 500_000) -> float:
    env = simpy.Environment()

    def ticker():
        for _ in range(n):
            yield env.timeout(1)

    env.process(ticker())
    t0 = time.process_time()
    env.run()
    return n / (time.process_time() - t0)


def slots_per_s(scenario_path: Path, planner: str) -> tuple[float, int]:
    s = load_scenario(scenario_path)
    sim = Simulation(s, make_planner(planner), record=True)
    t0 = time.process_time()
    sim.run()
    return sim.slots / (time.process_time() - t0), sim.slots


def day_wall_s(scenario_path: Path, planner: str) -> float:
    t0 = time.perf_counter()
    s = load_scenario(scenario_path)
    Simulation(s, make_planner(planner), record=True).run()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--bare-events", type=int, default=500_000, help="timeouts of each bare SimPy run")
    args = ap.parse_args()
    if args.repeat < 1 or args.bare_events < 1000:
        ap.error("--repeat must be at least 1 and --bare-events at least 1000")
    diurnal, large = ROOT / "scenarios/diurnal.yaml", ROOT / "scenarios/large.yaml"
    pairs = [(bare_simpy_events_per_s(args.bare_events), slots_per_s(diurnal, "greedy")[0]) for _ in range(args.repeat)]
    bare, sps = max(b for b, _ in pairs), max(r for _, r in pairs)
    per_repeat = [b / r for b, r in pairs]
    cost, low, high = geometric_mean_interval(per_repeat)
    large_greedy = min(day_wall_s(large, "greedy") for _ in range(args.repeat))
    large_tsp = min(day_wall_s(large, "tsp") for _ in range(args.repeat))
    print(f"bare SimPy           {bare:12,.0f} events/s")
    interval = "" if low is None else f" [{low:.1f}, {high:.1f}]"
    print(f"diurnal / greedy     {sps:12,.0f} slots/s   = {cost:.1f}{interval} bare events per slot (floor 15)")
    print(f"large day / greedy   {large_greedy:12.2f} s wall (floor 10)")
    print(f"large day / tsp      {large_tsp:12.2f} s wall")
    print(
        json.dumps(
            {
                "slots_per_s": round(sps, 1),
                "bare_simpy_events_per_s": round(bare, 1),
                "slot_cost_in_bare_events": round(cost, 2),
                "slot_cost_per_repeat": [round(c, 2) for c in per_repeat],
                "slot_cost_ci95": [None if low is None else round(low, 2), None if high is None else round(high, 2)],
                "slot_cost_best_of_each": round(bare / sps, 2),
                "large_day_wall_s": round(max(large_greedy, large_tsp), 3),
            }
        )
    )


if __name__ == "__main__":
    main()
