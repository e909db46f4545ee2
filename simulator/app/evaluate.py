"""Evaluation table: planners x shipped scenarios x seeds, mean and 95% CI of bits per joule and
collection ratio, and depletion count; ``--floor MODEL...`` checks candidate ``dqn-target`` models
against issue 3's quality floor instead (the model-selection protocol of docs/dqn.md).
``python -m simulator.app.evaluate --help``."""

from __future__ import annotations

import argparse
import json
import math
from concurrent.futures import ProcessPoolExecutor
from itertools import product

import numpy as np
from scipy import stats

SCENARIOS = ["diurnal", "migration", "burst", "static", "paper", "large"]


def one(args: tuple) -> dict:
    """One episode: (scenario name, planner, seed, model or None, dqn epsilon or None)."""
    import torch

    torch.set_num_threads(1)
    from planners.registry import make_planner
    from simulator.episode import run_episode
    from simulator.scenario import load_scenario

    name, planner, seed, model, epsilon = args
    s = load_scenario(f"scenarios/{name}.yaml").with_seed(seed)
    kwargs = {"model": model} if model else {}
    if planner == "dqn" and epsilon is not None:
        kwargs["epsilon"] = epsilon
    agent = make_planner(planner, **kwargs)
    _, m = run_episode(s, agent, record=False)
    return {"scenario": name, "planner": planner, "seed": seed, "bits_per_joule": m["bits_per_joule"],
            "collection_ratio": m["collection_ratio"], "depleted": m["depleted"]}


def ci95(xs: list[float]) -> tuple[float, float]:
    a = np.asarray(xs, dtype=float)
    if len(a) < 2:
        return float(a.mean()), 0.0
    half = stats.t.ppf(0.975, len(a) - 1) * a.std(ddof=1) / math.sqrt(len(a))
    return float(a.mean()), float(half)


def table(rows: list[dict], scenarios: list[str], planners: list[str]) -> str:
    lines = ["| scenario | planner | bits/J (mean ± 95% CI) | collection ratio % (mean ± 95% CI) | depletions | n |",
             "|---|---|---|---|---|---|"]
    for sc in scenarios:
        for pl in planners:
            sel = [r for r in rows if r["scenario"] == sc and r["planner"] == pl]
            if not sel:
                continue
            b, bh = ci95([r["bits_per_joule"] for r in sel])
            c, ch = ci95([100 * r["collection_ratio"] for r in sel])
            lines.append(f"| {sc} | {pl} | {b:.2f} ± {bh:.2f} | {c:.2f} ± {ch:.2f} | "
                         f"{sum(r['depleted'] for r in sel)} | {len(sel)} |")
    return "\n".join(lines)


FLOOR_SCENARIOS = ["diurnal", "migration", "burst"]
FLOOR_GAP_POINTS = 2.0  # mean collection ratio at most this far below the best static planner


def floor_report(rows: list[dict], models: list[str], scenarios: list[str]) -> list[str]:
    """Per model: on every seed more bits/J than greedy and tsp, and a mean collection ratio within
    FLOOR_GAP_POINTS of the better of them, on each scenario."""
    def one_run(planner, sc, seed, model=None):
        return next(r for r in rows if (r["planner"], r["scenario"], r["seed"], r.get("model")) == (planner, sc, seed, model))

    seeds = sorted({r["seed"] for r in rows})
    lines = []
    for m in models:
        passed, parts = True, []
        for sc in scenarios:
            mine = [one_run("dqn-target", sc, s, m) for s in seeds]
            static = {p: [one_run(p, sc, s) for s in seeds] for p in ("greedy", "tsp")}
            beats = all(r["bits_per_joule"] > max(static[p][i]["bits_per_joule"] for p in static)
                        for i, r in enumerate(mine))
            best = max(np.mean([r["collection_ratio"] for r in static[p]]) for p in static)
            gap = 100 * (best - np.mean([r["collection_ratio"] for r in mine]))
            passed &= beats and gap <= FLOOR_GAP_POINTS
            parts.append(f"{sc}: {np.mean([r['bits_per_joule'] for r in mine]):.1f} bits/J, "
                         f"{'beats both on every seed' if beats else 'NOT above both on every seed'}, "
                         f"collection {gap:+.2f} points below the best static")
        lines.append(f"{'PASS' if passed else 'fail'} {m}: " + "; ".join(parts))
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--planners", default="greedy,tsp,dqn,dqn-target")
    ap.add_argument("--seeds", default="1-10", help="a range A-B or a comma list")
    ap.add_argument("--model", default=None, help="model for the learned planner(s) named in --model-for")
    ap.add_argument("--model-for", default="dqn-target")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", default=None, help="also write the per-episode rows here")
    ap.add_argument("--dqn-epsilon", type=float, default=None,
                    help="the four-move dqn planner's epsilon (default: the planner's own, 0.2)")
    ap.add_argument("--floor", nargs="+", default=None, metavar="MODEL",
                    help="check these dqn-target models against the quality floor (on diurnal, migration, burst)")
    a = ap.parse_args()
    if "-" in a.seeds:
        lo, hi = (int(v) for v in a.seeds.split("-"))
        seeds = list(range(lo, hi + 1))
    else:
        seeds = [int(v) for v in a.seeds.split(",")]
    scenarios, planners = a.scenarios.split(","), a.planners.split(",")
    if a.floor:
        scenarios = FLOOR_SCENARIOS
        jobs = [(sc, pl, sd, None, None) for sc, pl, sd in product(scenarios, ["greedy", "tsp"], seeds)]
        jobs += [(sc, "dqn-target", sd, m, None) for m in a.floor for sc, sd in product(scenarios, seeds)]
    else:
        jobs = [(sc, pl, sd, a.model if pl == a.model_for else None, a.dqn_epsilon)
                for sc, pl, sd in product(scenarios, planners, seeds)]
    with ProcessPoolExecutor(a.workers) as pool:
        rows = list(pool.map(one, jobs))
    for row, job in zip(rows, jobs):
        row["model"] = job[3]
    if a.json:
        from simulator import atomic

        atomic.write_text(a.json, json.dumps(rows, indent=1) + "\n")
    if a.floor:
        print("\n".join(floor_report(rows, a.floor, scenarios)))
        return
    print(table(rows, scenarios, planners))


if __name__ == "__main__":
    main()
