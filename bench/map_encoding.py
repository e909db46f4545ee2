"""dqn-map's map views on large grids: built from the channels' nonzero cells against the dense
m x m map, the same observations in the same run.

For each grid side, a world with K relays (range 1.5) and one pad; 300 decisions of a walk that
turns every 7 slots; for each decision the local and global views are built both ways (dense:
``_grid_channels`` + ``_local`` + ``_global``; sparse: ``_sparse_maps``, what ``encode_map`` uses
from ``SPARSE_FROM`` cells a side). CPU time (``time.process_time``), one JSON line per size:

  {"m": M, "k": K, "dense_ms": D, "sparse_ms": S, "dense_over_sparse": D / S, "max_abs_diff": E}

Usage: python bench/map_encoding.py [--m 100,300,500] [--k 20]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from planners.dqn import map_encoding as me
from planners.dqn.encoding_geometry import layout_of
from simulator.model import Simulation
from simulator.scenario import parse_scenario


def world(m: int, k: int) -> dict:
    rng = np.random.default_rng(1)
    flat = rng.choice(m * m, k + 1, replace=False)
    cells = [[int(c % m), int(c // m)] for c in flat]
    return {"name": f"map-{m}", "seed": 1, "horizon_s": 3600, "grid": {"size": m, "cell_m": 100},
            "clusters": [{"relay": c, "nodes": 2, "radius_m": 100, "traffic": {"profile": "constant", "rate": 0.01}}
                         for c in cells[1:]],
            "relays": {"buffer_bits": 2_000_000}, "link": {"rate_bps": 250_000, "range_cells": 1.5},
            "mobile": {"platform": {"type": "uav"}, "battery_j": 720_000, "start": cells[0], "recharge_power_w": 800},
            "safe_spots": [cells[0]], "reward": {"data_threshold_bits": 50_000, "energy_threshold_j": 1300}}


def measure(m: int, k: int, decisions: int = 300) -> dict:
    sim = Simulation(parse_scenario(world(m, k)), None, record=False)
    obs, history, moves = sim.begin(), me.VisitHistory(), ["north", "east", "south", "west"]
    dense_s = sparse_s = diff = 0.0
    for n in range(decisions):
        if obs is None:
            break
        visits, st, (x, y) = history.visit(obs), me._static(layout_of(obs)), obs.position
        t0 = time.process_time()
        grid = me._grid_channels(obs, st, visits)
        dense = np.concatenate([me._local(grid, x, y).ravel(), me._global(grid, st, x, y).ravel()])
        t1 = time.process_time()
        local, pooled = me._sparse_maps(obs, st, history)
        sparse = np.concatenate([local.ravel(), pooled.ravel()])
        t2 = time.process_time()
        dense_s, sparse_s, diff = dense_s + t1 - t0, sparse_s + t2 - t1, max(diff, float(np.abs(dense - sparse).max()))
        obs = sim.step(moves[(n // 7) % 4])
    return {"m": m, "k": k, "dense_ms": round(1000 * dense_s / decisions, 3), "sparse_ms": round(1000 * sparse_s / decisions, 3),
            "dense_over_sparse": round(dense_s / sparse_s, 1), "max_abs_diff": diff}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--m", default="100,300,500", help="grid sides, comma-separated")
    ap.add_argument("--k", type=int, default=20, help="relays")
    args = ap.parse_args()
    for m in (int(v) for v in args.m.split(",")):
        print(json.dumps(measure(m, args.k)), flush=True)


if __name__ == "__main__":
    main()
