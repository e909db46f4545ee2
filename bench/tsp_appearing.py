"""tsp where relays appear one a slot, against greedy on the same world, in the same run.

N clusters of one node each on a 100 x 100 grid (a UAV, one safe spot, six simulated hours); the
i-th cluster appears at i slots, in id order (``rising``) or in falling id order (``falling``).
tsp caches a tour per relay set, so every appearance is a new set: above 64 relays its tour is
grown by one insertion when relays appear in id order, and searched anew when the first 64 change.
One JSON line per size and order, CPU seconds (``time.process_time``, so that other work on a
shared machine moves both sides alike):

  {"n": N, "order": "rising", "tsp_cpu_s": T, "greedy_cpu_s": G, "tsp_over_greedy": T / G}

Usage: python bench/tsp_appearing.py [--n 100,200,1000] [--orders rising,falling]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from planners import make_planner
from simulator.model import Simulation
from simulator.scenario import parse_scenario

SLOT_S = 10.0  # 100 m cells at 10 m/s


def world(n: int, rising: bool) -> dict:
    rng = np.random.default_rng(7)
    flat = rng.choice(100 * 100, size=n + 1, replace=False)
    cells = [[int(c % 100), int(c // 100)] for c in flat]
    when = range(n) if rising else range(n - 1, -1, -1)
    clusters = [{"relay": c, "nodes": 1, "radius_m": 150, "active_from_s": SLOT_S * t,
                 "traffic": {"profile": "constant", "rate": 0.01}} for c, t in zip(cells[1:], when)]
    return {"name": f"appearing-{n}", "seed": 1, "horizon_s": 6 * 3600.0, "grid": {"size": 100, "cell_m": 100},
            "clusters": clusters, "relays": {"buffer_bits": 2_000_000},
            "link": {"rate_bps": 250_000, "range_cells": 1.5},
            "mobile": {"platform": {"type": "uav", "speed_mps": 10, "altitude_m": 50}, "battery_j": 720_000,
                       "start": cells[0], "recharge_power_w": 800},
            "safe_spots": [cells[0]], "moves": ["north", "east", "south", "west", "hover"],
            "reward": {"data_threshold_bits": 50_000, "energy_threshold_j": 1300}}


def cpu_seconds(scenario, planner: str) -> float:
    start = time.process_time()
    Simulation(scenario, make_planner(planner), record=False).run()
    return time.process_time() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", default="100,200", help="relay counts, comma-separated")
    ap.add_argument("--orders", default="rising,falling", help="rising and/or falling id order")
    args = ap.parse_args()
    for n in (int(v) for v in args.n.split(",")):
        for order in args.orders.split(","):
            scenario = parse_scenario(world(n, rising=order == "rising"))
            tsp, greedy = cpu_seconds(scenario, "tsp"), cpu_seconds(scenario, "greedy")
            print(json.dumps({"n": n, "order": order, "tsp_cpu_s": round(tsp, 3), "greedy_cpu_s": round(greedy, 3),
                              "tsp_over_greedy": round(tsp / greedy, 2)}), flush=True)


if __name__ == "__main__":
    main()
