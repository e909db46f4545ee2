"""Run a sweep plan: skip what ``--resume`` finds finished, run the rest on a backend, persist each
episode as it completes, and return every record in plan order (never completion order)."""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from simulator import atomic as files
from simulator.app.compare.backends import default_workers, run_local, run_ray
from simulator.app.compare.plan import EpisodeSpec, PlanError, SweepPlan
from simulator.app.compare.store import EpisodeStore

Progress = Callable[[dict], None]


@dataclass
class SweepResult:
    records: list[dict]  # plan order: scenario, planner, seed as given on the command line
    ran: int = 0
    reused: int = 0
    run_id: str = ""
    todo: list[EpisodeSpec] = field(default_factory=list)

    @property
    def failed(self) -> list[dict]:
        return [r for r in self.records if r["status"] != "ok"]


def pending_specs(plan: SweepPlan, store: EpisodeStore, retry_failed: bool = False) -> tuple[list[EpisodeSpec], dict]:
    done: dict[tuple, dict] = {}
    todo = []
    for spec in plan.specs:
        rec = store.load(spec)
        if rec is None or (retry_failed and rec.get("status") != "ok"):
            todo.append(spec)
        else:
            done[spec.order] = rec
    return todo, done


def run_sweep(
    plan: SweepPlan,
    out: Path,
    *,
    backend: str = "local",
    workers: int | None = None,
    ray_address: str | None = None,
    resume: bool = False,
    retry_failed: bool = False,
    on_start: Callable[[int, int], None] | None = None,
    on_episode: Progress | None = None,
) -> SweepResult:
    out = Path(out)
    store = EpisodeStore(out)
    if not resume and store.count():
        raise PlanError(
            f"--out {out}: already holds a sweep ({store.count()} finished episodes under {store.root}); "
            "pass --resume to continue it (only missing episodes run) or choose another folder"
        )
    if resume:
        store.remove_partial_writes()
    todo, done = pending_specs(plan, store, retry_failed) if resume else (list(plan.specs), {})
    run_id = f"{os.getpid()}-{time.time_ns()}"
    out.mkdir(parents=True, exist_ok=True)
    files.write_text(out / "sweep.json", json.dumps(plan.describe(), indent=2) + "\n")
    if on_start:
        on_start(len(done), len(todo))
    by_order = {s.order: s for s in todo}
    # Longest scenarios first, so the pool does not end waiting on one long episode.
    queue = sorted(todo, key=lambda s: (-s.scenario.horizon_s, s.order))
    if backend == "local":
        stream = run_local(queue, workers or default_workers())
    elif backend == "ray":
        stream = run_ray(queue, ray_address, workers)
    else:
        raise PlanError(f"--backend {backend!r}: choose local or ray")
    ran = 0
    for record in stream:
        spec = by_order[tuple(record["order"])]
        record["run_id"] = run_id
        done[spec.order] = store.save(spec, record)
        ran += 1
        if on_episode:
            on_episode(done[spec.order])
    records = [done[s.order] for s in plan.specs]
    return SweepResult(records=records, ran=ran, reused=len(plan.specs) - ran, run_id=run_id, todo=todo)
