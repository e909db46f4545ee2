"""Simulator speed against bare SimPy, measured in the same process.

Runs diurnal.yaml with the greedy planner (as `collector-sim run` does: trace recorded) and
large.yaml's whole simulated day, and a bare SimPy loop of timeouts. Prints a table and, as its
last line, one JSON object:

  slots_per_s               model slots per second on diurnal.yaml (greedy, best of --repeat)
  bare_simpy_events_per_s   bare SimPy timeouts per second (best of --repeat)
  slot_cost_in_bare_events  how many bare SimPy events one slot costs (floor: <= 15)
  large_day_wall_s          wall seconds for large.yaml's simulated day, set-up included (floor: <= 10)

The slot and bare rates are timed in process CPU time (``time.process_time``), so that other
work on a shared machine, which stretches both unevenly in wall time, does not move their
ratio; the large day is wall time.

Usage: python bench/sim_speed.py [--repeat N]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import simpy

from planners import make_planner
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
    args = ap.parse_args()
    diurnal, large = ROOT / "scenarios/diurnal.yaml", ROOT / "scenarios/large.yaml"
    bare = max(bare_simpy_events_per_s() for _ in range(args.repeat))
    sps = max(slots_per_s(diurnal, "greedy")[0] for _ in range(args.repeat))
    large_greedy = min(day_wall_s(large, "greedy") for _ in range(args.repeat))
    large_tsp = min(day_wall_s(large, "tsp") for _ in range(args.repeat))
    cost = bare / sps
    print(f"bare SimPy           {bare:12,.0f} events/s")
    print(f"diurnal / greedy     {sps:12,.0f} slots/s   = {cost:.1f} bare events per slot (floor 15)")
    print(f"large day / greedy   {large_greedy:12.2f} s wall (floor 10)")
    print(f"large day / tsp      {large_tsp:12.2f} s wall")
    print(
        json.dumps(
            {
                "slots_per_s": round(sps, 1),
                "bare_simpy_events_per_s": round(bare, 1),
                "slot_cost_in_bare_events": round(cost, 2),
                "large_day_wall_s": round(max(large_greedy, large_tsp), 3),
            }
        )
    )


if __name__ == "__main__":
    main()
