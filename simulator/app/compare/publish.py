"""From sorted episode records to every file of DIR: tables, summary and the report."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from simulator.app.compare import stats
from simulator.app.compare.plan import SweepPlan
from simulator.app.compare.report import write_report
from simulator.app.compare.tables import summary_document, write_tables


@dataclass
class Published:
    paths: list[Path]  # every file written
    problems: list[str]  # what the report could not draw ("what: Error: message"); empty when complete


def publish(out: Path, plan: SweepPlan, records: list[dict], reference: str) -> Published:
    """Write the tables first, then the report: a figure or cell that cannot be drawn is noted in
    the report and in ``problems``, never costs the other files."""
    scenarios = [name for name, _, _ in plan.scenarios]
    summary = stats.summarize(records, scenarios, plan.planners)
    paired = stats.paired(records, scenarios, plan.planners, reference)
    document = summary_document(plan.describe(), reference, summary, paired)
    written = write_tables(out, records, document)
    report = write_report(out, records, document, load_trajectories(out, records, document))
    return Published(written + report.paths, report.problems)


def load_trajectories(out: Path, records: list[dict], document: dict) -> dict[tuple[str, str], bytes]:
    seed0 = {s["name"]: s["seeds"][0] for s in document["sweep"]["scenarios"]}  # not an earlier plan's first seed
    found = {}
    for r in records:
        name = r.get("trajectory")
        if r["status"] == "ok" and name and r["seed"] == seed0.get(r["scenario"]):
            p = Path(out) / "episodes" / name
            if p.is_file():
                found[(r["scenario"], r["planner"])] = p.read_bytes()
    return found

