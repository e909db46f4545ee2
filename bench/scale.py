"""Scale: episode wall time and peak memory against the number of IoT nodes N and relays K.

Each size is large.yaml's world (diurnal traffic, greedy; one simulated day unless ``--days``)
grown to N nodes over K relays on a grid that keeps the relay density, run in its own process so
that its peak RSS (VmHWM of /proc/self/status, Linux) is its own. Two more processes per size: the
traffic alone (the plan built and every arrival streamed into the relays, slot by slot, no
planner: the "build" whose cost must not grow with K), and a bare SimPy loop of as many timeouts as
the episode has slots, the baseline of the same run. One JSON line per size:

  {"n": N, "k": K, "arrivals": A, "slots": S, "wall_s": W, "cpu_s": C, "peak_rss_mb": M,
   "traffic_wall_s": T, "traffic_cpu_s": Tc, "traffic_peak_rss_mb": Tm, "bare_simpy_wall_s": B,
   "wall_over_bare": W / B}

then one line with the fitted growth exponents (least squares on log-log): wall and peak RSS
against N at the largest K, and episode and traffic CPU time against K at fixed N (CPU time: the
machine may be shared). The work budget is raised for the bench (each size is what it says); a
size outside the scenario's field bounds (more than 100,000 nodes per relay) reports the error.

Usage: python bench/scale.py [--n 1000,10000,100000,1000000] [--k 5,50,500] [--rate 0.001] [--days 1]
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

CHILD = r"""
import json, math, sys, time
import simpy
from planners import make_planner
from simulator.budget import limits_with
from simulator.model import Simulation
from simulator.relays import RelayBank
from simulator.scenario import parse_scenario
from simulator.traffic import build_traffic

def peak_mb():
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmHWM:")) / 1024

n, k, rate, days, mode = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4]), sys.argv[5]
grid = max(10, int(round(math.sqrt(k * 50))))  # large.yaml: 50 relays on 50 x 50
data = {
    "name": f"scale-{n}-{k}", "seed": 1, "horizon_s": 86400 * days,
    "grid": {"size": grid, "cell_m": 100},
    "clusters": [{"count": k, "nodes": max(1, n // k), "radius_m": 150,
                  "traffic": {"profile": "diurnal", "mean_rate": rate, "amplitude": 0.8, "peak_hour": "random"}}],
    "relays": {"buffer_bits": 2_000_000}, "link": {"rate_bps": 250_000, "range_cells": 1.5},
    "mobile": {"platform": {"type": "uav", "speed_mps": 10, "altitude_m": 50}, "battery_j": 720_000,
               "start": [grid // 2, grid // 2], "recharge_power_w": 800},
    "safe_spots": [[grid // 2, grid // 2]], "moves": ["north", "east", "south", "west", "hover"],
    "migration": {"rate_per_node_per_h": 0.001},
    "reward": {"data_threshold_bits": 50_000, "energy_threshold_j": 1300},
}
s = parse_scenario(data, "scale", limits=limits_with(max_packets=1e12, max_nodes=1e12, max_held_packets=1e12,
                                                     max_slots=1e12, max_trace_cells=1e13))
slots = int(s.horizon_s // s.slot_s)
t0, c0 = time.perf_counter(), time.process_time()
if mode == "bare":
    env = simpy.Environment()
    def ticker():
        for _ in range(slots):
            yield env.timeout(1)
    env.process(ticker())
    env.run()
    print(json.dumps({"wall_s": time.perf_counter() - t0})); sys.exit()
if mode == "traffic":
    bank = RelayBank(build_traffic(s))
    for i in range(1, slots + 1):
        bank.sync(min(i * s.slot_s, s.horizon_s))
    bank.sync(s.horizon_s)
    print(json.dumps({"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0, "peak_rss_mb": peak_mb(),
                      "arrivals": int(bank.received_packets().sum())})); sys.exit()
sim = Simulation(s, make_planner("greedy"), record=True)
sim.run()
print(json.dumps({"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0, "peak_rss_mb": peak_mb(),
                  "slots": sim.slots, "arrivals": int(sim.bank.received_packets().sum())}))
"""


def run_child(n: int, k: int, rate: float, days: float, mode: str) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, str(n), str(k), str(rate), str(days), mode],
                         cwd=ROOT, capture_output=True, text=True, timeout=3600)
    if out.returncode != 0:
        return {"error": (out.stderr.strip().splitlines() or ["?"])[-1]}
    return json.loads(out.stdout.strip().splitlines()[-1])


def exponent(xs: list[float], ys: list[float]) -> float | None:
    pts = [(math.log(x), math.log(y)) for x, y in zip(xs, ys) if x > 0 and y > 0]
    if len(pts) < 2:
        return None
    a = np.array(pts)
    return round(float(np.polyfit(a[:, 0], a[:, 1], 1)[0]), 3)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", default="1000,10000,100000,1000000", help="comma-separated node counts")
    ap.add_argument("--k", default="5,50,500", help="comma-separated relay counts")
    ap.add_argument("--rate", type=float, default=0.001, help="mean packets per second per node")
    ap.add_argument("--days", type=float, default=1.0, help="simulated days per episode")
    a = ap.parse_args()
    ns, ks = [int(v) for v in a.n.split(",")], [int(v) for v in a.k.split(",")]
    rows = []
    for k in ks:
        for n in ns:
            if n < k:
                continue
            row = {"n": n, "k": k, **run_child(n, k, a.rate, a.days, "model")}
            if "error" not in row:
                traffic = run_child(n, k, a.rate, a.days, "traffic")
                row.update({f"traffic_{key}": traffic.get(key) for key in ("wall_s", "cpu_s", "peak_rss_mb")})
                bare = run_child(n, k, a.rate, a.days, "bare")
                row["bare_simpy_wall_s"] = bare.get("wall_s")
                if bare.get("wall_s"):
                    row["wall_over_bare"] = round(row["wall_s"] / bare["wall_s"], 2)
            rows.append(row)
            print(json.dumps(row), flush=True)
    ok = [r for r in rows if "error" not in r]
    top_k = max(ks)
    at_k = [r for r in ok if r["k"] == top_k]
    mid_n = sorted({r["n"] for r in ok})[len({r["n"] for r in ok}) // 2] if ok else None
    at_n = [r for r in ok if r["n"] == mid_n]
    print(json.dumps({
        "fit": "log-log least squares",
        f"wall_vs_n_at_k{top_k}": exponent([r["n"] for r in at_k], [r["wall_s"] for r in at_k]),
        f"rss_vs_n_at_k{top_k}": exponent([r["n"] for r in at_k], [r["peak_rss_mb"] for r in at_k]),
        f"cpu_vs_k_at_n{mid_n}": exponent([r["k"] for r in at_n], [r["cpu_s"] for r in at_n]),
        f"traffic_cpu_vs_k_at_n{mid_n}": exponent([r["k"] for r in at_n], [r["traffic_cpu_s"] for r in at_n]),
    }))


if __name__ == "__main__":
    main()
