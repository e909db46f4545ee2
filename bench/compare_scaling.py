"""Wall time of a `collector-sim compare` sweep with 1 and 2 workers, and the speed-up.

The sweep: 2 scenarios (diurnal, static: the shipped files, full horizons) x 3 planners (greedy,
tsp, random) x 8 paired seeds = 48 episodes, run by ``simulator.app.compare.sweep.run_sweep`` exactly
as the command does (process pool, planners cached per worker, every episode persisted atomically,
showcase trajectories rendered). The report step (serial statistics and figures) is timed once,
separately. A tiny warm-up sweep starts the fork server first, so neither timed run pays for it.

    .venv/bin/python bench/compare_scaling.py [--seeds 8] [--repeat 1]

Baseline measured in the same run, right before each sweep: the speed-up of a fixed pure-Python
CPU loop split over 1 and 2 processes (``machine_speedup``), i.e. what the machine offers at that
moment; ~2 on an idle 2-core machine, less when other jobs share the cores. ``efficiency`` =
speedup / machine_speedup tells the sweep's own scaling apart from that contention.

Last line: a JSON object with both times and the speed-up (the floor is 1.7 on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from simulator.app.compare.plan import build_plan
from simulator.app.compare.publish import publish
from simulator.app.compare.sweep import run_sweep
from simulator.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = [ROOT / "scenarios" / "diurnal.yaml", ROOT / "scenarios" / "static.yaml"]
PLANNERS = ["greedy", "tsp", "random"]


def _burn(n: int) -> int:
    x = 0
    for i in range(n):
        x += i * i
    return x


def burn_time(workers: int, chunks: int = 8, n: int = 2_000_000) -> float:
    """Wall time of a fixed pure-Python CPU load split over ``workers`` processes."""
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(workers) as ex:
        list(ex.map(_burn, [1000] * workers))  # start the workers first
        t0 = time.perf_counter()
        list(ex.map(_burn, [n] * chunks))
        return time.perf_counter() - t0


def timed_sweep(plan, workers: int) -> tuple[float, list[dict], Path]:
    out = Path(tempfile.mkdtemp(prefix=f"compare-w{workers}-"))
    t0 = time.perf_counter()
    result = run_sweep(plan, out, workers=workers)
    return time.perf_counter() - t0, result.records, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--repeat", type=int, default=1, help="best of N runs per worker count")
    args = ap.parse_args()

    plan = build_plan([(p, load_scenario(p)) for p in SCENARIOS], PLANNERS, args.seeds)
    warm = build_plan([(SCENARIOS[1], load_scenario(SCENARIOS[1]).model_copy(update={"horizon_s": 600.0}))], ["greedy"], 2)
    run_sweep(warm, Path(tempfile.mkdtemp(prefix="compare-warm-")), workers=2)

    load = os.getloadavg()[0]
    if load > 0.5:
        print(f"note: load average {load:.1f} before the runs: other processes compete for the cores, "
              "so the speed-up understates the sweep's", flush=True)
    times = {1: [], 2: []}
    burn = {1: [], 2: []}
    report_s = None
    for _ in range(args.repeat):
        for w in (1, 2):
            burn[w].append(burn_time(w))  # the baseline, right before the sweep it calibrates
            t, records, out = timed_sweep(plan, w)
            times[w].append(t)
            wall = sum(r["wall_s"] for r in records)
            cpu = sum(r["cpu_s"] for r in records)
            if report_s is None:
                t0 = time.perf_counter()
                publish(out, plan, records, "tsp")
                report_s = time.perf_counter() - t0
            print(f"workers={w}: {len(records)} episodes in {t:.2f} s (sum over episodes: {wall:.2f} s wall, "
                  f"{cpu:.2f} s CPU)", flush=True)
    t1, t2 = min(times[1]), min(times[2])
    machine = min(burn[1]) / min(burn[2])
    print(f"report (serial, once, not in the sweep times): {report_s:.2f} s")
    print(json.dumps({
        "episodes": len(plan.specs), "workers_1_s": round(t1, 3), "workers_2_s": round(t2, 3),
        "speedup": round(t1 / t2, 3),
        "machine_speedup": round(machine, 3), "efficiency": round(t1 / t2 / machine, 3), "report_s": round(report_s, 3), "load_avg_before": round(load, 2),
        "floor": 1.7,
    }))


if __name__ == "__main__":
    main()
