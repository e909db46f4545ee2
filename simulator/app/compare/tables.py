"""results.csv, summary.csv and summary.json (all written atomically, all deterministic: no
timings or paths of this machine in them, so two runs of a sweep give identical files)."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

from simulator import atomic as files
from simulator.app.compare.stats import BOOTSTRAP_SEED, CONFIDENCE, N_RESAMPLES
from simulator.metrics import HEADLINE

BASE_COLUMNS = ("scenario", "planner", "seed", "status", "error")
# n: the values behind a metric's mean and CI (fewer than n_ok where an episode has none, e.g. latency)
SUMMARY_COLUMNS = ("scenario", "planner", "metric", "n_ok", "n_failed", "n", "mean", "median", "iqm", "ci_low", "ci_high")


def metric_columns(records: list[dict]) -> list[str]:
    """The headline metrics first, then every other scalar of metrics.json alphabetically (the
    order does not depend on which episode finished first or came from --resume)."""
    names = {k for r in records if r["status"] == "ok" for k in r["metrics"]}
    return [m for m in HEADLINE if m in names] + sorted(names - set(HEADLINE))


def _csv(rows, header) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    return buf.getvalue()


def _cell(v) -> str:
    return "" if v is None else repr(v) if isinstance(v, float) else str(v)


def results_csv(records: list[dict]) -> str:
    cols = metric_columns(records)
    rows = []
    for r in records:
        m = r.get("metrics") or {}
        rows.append([r["scenario"], r["planner"], r["seed"], r["status"], r["error"] or "", *(_cell(m.get(c)) for c in cols)])
    return _csv(rows, [*BASE_COLUMNS, *cols])


def summary_csv(summary: list[dict]) -> str:
    rows = []
    for s in summary:
        for metric, d in s["metrics"].items():
            rows.append([s["scenario"], s["planner"], metric, s["n_ok"], s["n_failed"],
                         *(_cell(d[k]) for k in ("n", "mean", "median", "iqm", "ci_low", "ci_high"))])
    return _csv(rows, SUMMARY_COLUMNS)


def summary_document(plan_info: dict, reference: str, summary: list[dict], paired: list[dict]) -> dict:
    return {
        "sweep": plan_info,
        "reference": reference,
        "statistics": {
            "confidence_level": CONFIDENCE,
            "interval": "bootstrap CI of the mean, scipy.stats.bootstrap, BCa (percentile if BCa is undefined)",
            "n_resamples": N_RESAMPLES,
            "bootstrap_seed": BOOTSTRAP_SEED,
            "iqm": "scipy.stats.trim_mean(x, 0.25)",
            "over": "successful episodes only; failed episodes are counted in n_failed",
            "prob_improvement": "share of paired seeds on which the planner beats the reference (ties 1/2); "
            "poi_ci_*: Wilson score interval",
        },
        "summary": summary,
        "paired": paired,
    }


def write_tables(out: Path, records: list[dict], document: dict) -> list[Path]:
    out = Path(out)
    files.write_text(out / "results.csv", results_csv(records))
    files.write_text(out / "summary.csv", summary_csv(document["summary"]))
    files.write_text(out / "summary.json", json.dumps(document, indent=2) + "\n")
    return [out / "results.csv", out / "summary.csv", out / "summary.json"]
