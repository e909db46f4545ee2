"""``collector-sim floor SWEEP_DIR``: the quality floor of a learned planner, read off a finished
``compare`` sweep (the one evaluation path: the sweep's episode records and its summary.json).

A candidate passes a scenario when
- its mean bits/J is above the best static planner's (the static planner with the best mean bits/J
  on that scenario) with the 95% bootstrap CI of the paired per-seed difference above zero;
- its mean collection ratio is at most ``--gap`` points below the best static planner's mean;
- it never depletes, and none of its episodes failed (raised instead of finishing).
Only the episodes of the plan in summary.json count (its scenarios at their recorded content, its
seeds, its planners): a folder a resumed sweep shares may hold others.
With ``--pooled`` the sweep's scenarios are one family (e.g. 50 generated test worlds): the
best static planner is the one with the best mean bits/J relative to the family's per-world best,
the pairs are (world, seed), and a pair's difference is relative (candidate / static - 1), so a
world with large bits/J does not outweigh the others.
This is the model-selection protocol of docs/dqn.md: run it on a sweep over generated validation
worlds, never on the shipped scenario files it will be judged on.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import typer

from simulator.app.console import console, fail

DEFAULT_STATIC = ("greedy", "tsp", "lookahead")
DEFAULT_GAP_POINTS = 2.0


@dataclass(frozen=True)
class Verdict:
    candidate: str
    scenario: str
    best_static: str
    bits_diff: float | None
    bits_ci_low: float | None
    collection_gap_points: float | None  # None: the candidate (or the static planner) collected in no episode
    depletions: int
    failed_episodes: int  # the candidate's episodes that raised instead of finishing
    passed: bool
    relative: bool = False  # bits_diff is candidate / static - 1 (pooled), not bits/J

    def line(self) -> str:
        def shown(v: float | None) -> str:
            if v is None:
                return "n/a"
            return f"{100 * v:+.1f}%" if self.relative else f"{v:+.2f}"

        diff = "n/a" if self.bits_diff is None else f"{shown(self.bits_diff)} bits/J (CI low {shown(self.bits_ci_low)})"
        failed = f", {self.failed_episodes} failed episodes" if self.failed_episodes else ""
        g = self.collection_gap_points
        gap = "n/a" if g is None else f"{g:.2f} points below" if g >= 0 else f"{-g:.2f} points above"
        return (f"{'PASS' if self.passed else 'fail'} {self.candidate} on {self.scenario}: vs {self.best_static} "
                f"{diff}, collection {gap}, {self.depletions} depletions"
                f"{failed}")


def load_sweep(out: Path) -> tuple[dict, list[dict]]:
    """summary.json and the finished episode records of a compare sweep folder."""
    try:
        document = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise ValueError(f"{out}: not a finished compare sweep (summary.json: {e})") from None
    from simulator.app.compare.store import EpisodeStore

    records = []
    for p in sorted(EpisodeStore(out).finished()):
        try:
            record = json.loads(p.read_text(encoding="utf-8"))
            if not isinstance(record, dict) or not {"scenario", "planner", "seed", "status"} <= record.keys():
                raise ValueError("no scenario, planner, seed and status")
        except (OSError, ValueError) as e:
            raise ValueError(f"{p}: not an episode record ({e}); `collector-sim compare ... --resume` runs it again") from None
        records.append(record)
    return document, planned_records(document, records, out)


def planned_records(document: dict, records: list[dict], out: Path) -> list[dict]:
    """The records of the sweep summary.json describes: an episode folder a resumed sweep shares
    keeps the episodes of its earlier plans (other seeds, an edited scenario), which must not
    count. Every planned episode must be there."""
    try:
        sweep = document["sweep"]
        plan = {(sc["name"], p, seed): sc["scenario_sha"] for sc in sweep["scenarios"] for p in sweep["planners"]
                for seed in sc["seeds"]}
    except (KeyError, TypeError) as e:
        raise ValueError(f"{out}/summary.json: no sweep plan in it (missing {e}); run the sweep again") from None
    kept = {}
    for r in records:
        key = (r["scenario"], r["planner"], r["seed"])
        if plan.get(key) == r.get("scenario_sha"):
            kept[key] = r
    missing = [k for k in plan if k not in kept]
    if missing:
        sc, planner, seed = missing[0]
        raise ValueError(f"{out}: {len(missing)} planned episodes have no record (the first: {planner} on {sc}, "
                         f"seed {seed}); finish the sweep with `collector-sim compare ... --resume`")
    return [kept[k] for k in plan]


def _passes(diff: dict, gap: float | None, gap_points: float, depletions: int, n_failed: int) -> bool:
    """The floor: paired CI of bits/J above zero, collection within the gap, no depletion or failure."""
    return (diff["ci_low"] is not None and diff["ci_low"] > 0 and gap is not None and gap <= gap_points
            and depletions == 0 and n_failed == 0)


def _mean(summary: dict, metric: str) -> float | None:
    return summary["metrics"][metric]["mean"]


def verdicts(document: dict, records: list[dict], candidates: list[str], static: list[str],
             gap_points: float = DEFAULT_GAP_POINTS) -> list[Verdict]:
    from simulator.app.compare.stats import DIRECTION, ok_values, paired_difference

    rows = {(s["scenario"], s["planner"]): s for s in document["summary"]}
    scenarios = [s["name"] for s in document["sweep"]["scenarios"]]
    present = _check_planners(document, candidates + static)
    out = []
    for sc in scenarios:
        by_planner = {p: [r for r in records if r["scenario"] == sc and r["planner"] == p] for p in present}
        scored = [(p, _mean(rows[(sc, p)], "bits_per_joule")) for p in static]
        best, _ = max(((p, b) for p, b in scored if b is not None), key=lambda pb: pb[1], default=(static[0], None))
        best_collection = _mean(rows[(sc, best)], "collection_ratio")
        for cand in candidates:
            diff = paired_difference(ok_values(by_planner[cand], "bits_per_joule"),
                                     ok_values(by_planner[best], "bits_per_joule"), DIRECTION["bits_per_joule"])
            collection = _mean(rows[(sc, cand)], "collection_ratio")
            gap = None if collection is None or best_collection is None else 100.0 * (best_collection - collection)
            depleted = ok_values(by_planner[cand], "depleted")
            n_failed = rows[(sc, cand)]["n_failed"]
            depletions = int(sum(depleted.values()))
            passed = _passes(diff, gap, gap_points, depletions, n_failed)
            out.append(Verdict(cand, sc, best, diff["mean_diff"], diff["ci_low"], gap, depletions, n_failed, passed))
    return out


def _check_planners(document: dict, wanted: list[str]) -> set[str]:
    present = {s["planner"] for s in document["summary"]}
    missing = sorted(set(wanted) - present)
    if missing:
        raise ValueError(f"planners {', '.join(missing)} are not in this sweep (it has {', '.join(sorted(present))})")
    return present


def _relative(candidate: dict, static: dict) -> tuple[dict, dict]:
    """Per pair, candidate / static - 1 against 0 (pairs where the static planner has 0 are left out)."""
    keys = [k for k in candidate if k in static and static[k] > 0]
    return {k: candidate[k] / static[k] - 1.0 for k in keys}, {k: 0.0 for k in keys}


def pooled_verdicts(document: dict, records: list[dict], candidates: list[str], static: list[str],
                    gap_points: float = DEFAULT_GAP_POINTS) -> list[Verdict]:
    """One verdict per candidate over all scenarios of the sweep taken as one family."""
    from simulator.app.compare.stats import DIRECTION, ok_values, paired_difference

    scenarios = [s["name"] for s in document["sweep"]["scenarios"]]
    _check_planners(document, candidates + static)

    def values(planner: str, metric: str) -> dict:
        return {(sc, seed): v for sc in scenarios
                for seed, v in ok_values([r for r in records if r["scenario"] == sc and r["planner"] == planner], metric).items()}

    bits = {p: values(p, "bits_per_joule") for p in set(candidates) | set(static)}
    best_per_pair: dict = {}
    for p in static:
        for k, v in bits[p].items():
            best_per_pair[k] = max(best_per_pair.get(k, 0.0), v)
    def score(p: str) -> float:
        shares = [v / best_per_pair[k] for k, v in bits[p].items() if best_per_pair.get(k, 0) > 0]
        return sum(shares) / len(shares) if shares else 0.0

    best = max(static, key=score)
    best_collection = values(best, "collection_ratio")
    out = []
    for cand in candidates:
        diff = paired_difference(*_relative(bits[cand], bits[best]), DIRECTION["bits_per_joule"])
        collection = values(cand, "collection_ratio")
        common = [k for k in collection if k in best_collection]
        gap = 100.0 * sum(best_collection[k] - collection[k] for k in common) / len(common) if common else None
        depletions = int(sum(values(cand, "depleted").values()))
        n_failed = sum(1 for r in records if r["planner"] == cand and r["status"] != "ok")
        passed = _passes(diff, gap, gap_points, depletions, n_failed)
        out.append(Verdict(cand, f"{len(scenarios)} scenarios pooled", best, diff["mean_diff"],
                           diff["ci_low"], gap, depletions, n_failed, passed, relative=True))
    return out


def floor(
    sweep: Path = typer.Argument(..., help="a finished `collector-sim compare` output folder"),
    candidates: str = typer.Option("ppo-target,dqn-target", "--candidates", "-c", help="comma-separated planners to judge (NAME or NAME@MODEL, as in the sweep)"),
    static: str = typer.Option(",".join(DEFAULT_STATIC), "--static", help="the static planners to beat (those present in the sweep)"),
    gap: float = typer.Option(DEFAULT_GAP_POINTS, "--gap", min=0.0, help="collection ratio points a candidate may lose to the best static planner"),
    pooled: bool = typer.Option(False, "--pooled", help="judge all scenarios of the sweep as one family (relative paired differences)"),
    json_out: Optional[Path] = typer.Option(None, "--json", help="also write the verdicts here"),
) -> None:
    """Check learned planners against the quality floor on a finished compare sweep (exit 1 if any fails)."""
    from simulator import atomic

    try:
        document, records = load_sweep(sweep)
        present = {s["planner"] for s in document["summary"]}
        judged = [c.strip() for c in candidates.split(",") if c.strip()]
        against = [p.strip() for p in static.split(",") if p.strip() and p.strip() in present]
        if not judged:
            raise ValueError("--candidates: give at least one planner")
        if not against:
            raise ValueError(f"--static: none of {static!r} is in this sweep")
        result = (pooled_verdicts if pooled else verdicts)(document, records, judged, against, gap)
    except ValueError as e:
        fail(str(e))
    for v in result:
        console.print(v.line(), highlight=False, soft_wrap=True)
    if json_out is not None:
        try:
            atomic.write_text(json_out, json.dumps([v.__dict__ for v in result], indent=1, allow_nan=False) + "\n")
        except OSError as e:  # exit 2, not floor's 1 (a candidate below the floor)
            fail(f"--json {json_out}: cannot write it ({e.strerror or e})")
    if not all(v.passed for v in result):
        raise typer.Exit(1)

