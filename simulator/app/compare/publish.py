"""From sorted episode records to every file of DIR: tables, summary and the report."""

from __future__ import annotations

from pathlib import Path

from simulator.app.compare import stats
from simulator.app.compare.plan import SweepPlan
from simulator.app.compare.report import load_trajectories, write_report
from simulator.app.compare.tables import summary_document, write_tables


def publish(out: Path, plan: SweepPlan, records: list[dict], reference: str) -> list[Path]:
    scenarios = [name for name, _, _ in plan.scenarios]
    summary = stats.summarize(records, scenarios, plan.planners)
    paired = stats.paired(records, scenarios, plan.planners, reference)
    document = summary_document(plan.describe(), reference, summary, paired)
    written = write_tables(out, records, document)
    written += write_report(out, records, document, load_trajectories(out, records))
    return written
