"""Planners on the generated validation (or test) family, through their planner classes:
``python -m planners.dqn.map_eval --planners dqn-map,dqn,greedy,random --worlds 20 --hours 6``.

Each world of ``world_family(family)`` is run for its first ``--hours`` (the same cut for every
planner) with its own seed; the output is one JSON line per planner with the mean bits/J, the mean
collection ratio, depletions, and the mean paired bits/J difference against ``--reference`` with
a 95% normal interval.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from planners.dqn.worlds import world_family
from planners.registry import make_planner
from simulator.episode import run_episode


def evaluate(planners: list[str], family: str, worlds: int, hours: float) -> dict[str, list[dict]]:
    scenarios = [w.model_copy(update={"horizon_s": hours * 3600.0}) for w in world_family(family, worlds)]
    out: dict[str, list[dict]] = {}
    for spec in planners:
        planner = make_planner(spec)
        rows = []
        for s in scenarios:
            _, m = run_episode(s, planner, record=False)
            rows.append({"world": s.name, "bits_per_joule": m["bits_per_joule"],
                         "collection_ratio": m["collection_ratio"], "depleted": bool(m["depleted"])})
        out[spec] = rows
    return out


def summary(results: dict[str, list[dict]], reference: str) -> list[dict]:
    ref = np.array([r["bits_per_joule"] for r in results[reference]])
    lines = []
    for name, rows in results.items():
        bpj = np.array([r["bits_per_joule"] for r in rows])
        diff = bpj - ref
        half = 1.96 * diff.std(ddof=1) / math.sqrt(len(diff)) if len(diff) > 1 else float("nan")
        lines.append({"planner": name, "worlds": len(rows), "bits_per_joule": round(float(bpj.mean()), 3),
                      "collection_ratio": round(float(np.mean([r["collection_ratio"] for r in rows])), 4),
                      "depletions": int(sum(r["depleted"] for r in rows)),
                      f"minus_{reference}": round(float(diff.mean()), 3), "ci95": round(float(half), 3)})
    return lines


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--planners", default="dqn-map,dqn,greedy,random")
    p.add_argument("--family", default="validation")
    p.add_argument("--worlds", type=int, default=20)
    p.add_argument("--hours", type=float, default=6.0)
    p.add_argument("--reference", default="greedy")
    args = p.parse_args(argv)
    names = args.planners.split(",")
    results = evaluate(names, args.family, args.worlds, args.hours)
    for line in summary(results, args.reference if args.reference in results else names[0]):
        print(json.dumps(line), flush=True)


if __name__ == "__main__":
    main()
