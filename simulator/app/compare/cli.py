"""``collector-sim compare``: the typer command (registered in simulator/app/cli.py).

Kept light at import time: the simulator, scipy and matplotlib load only when the command runs.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import List, Optional

import typer
from rich.markup import escape

from simulator.app.console import err_console, fail
from simulator.app.exit_codes import INTERRUPTED, TERMINATED


def compare(
    scenarios: List[Path] = typer.Argument(..., help="scenario YAML files"),
    planners: str = typer.Option("greedy,tsp,random", "--planners", "-p", help="comma-separated planner names (or module:Class)"),
    seeds: int = typer.Option(10, "--seeds", "-n", help="paired seeds per scenario: scenario.seed + 0 .. N-1"),
    out: Path = typer.Option(..., "--out", "-o", help="output folder"),
    workers: Optional[int] = typer.Option(None, "--workers", "-w", help="parallel processes (default: all cores; Ray local: 2; on a Ray cluster: episodes in flight, default 2 per cluster CPU)"),
    backend: str = typer.Option("local", "--backend", help="local (process pool) or ray"),
    ray_address: Optional[str] = typer.Option(None, "--ray-address", help="Ray cluster to join: HEAD_IP:PORT as `ray start --head` prints it, auto, or ray://HOST:10001 (default: start a local Ray)"),
    reference: Optional[str] = typer.Option(None, "--reference", help="planner the others are compared with (default tsp, else the first)"),
    resume: bool = typer.Option(False, "--resume", help="continue a sweep in --out: run only the missing episodes"),
    retry_failed: bool = typer.Option(False, "--retry-failed", help="with --resume, also rerun failed episodes"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress bar"),
) -> None:
    """Compare planners over scenarios x paired seeds: results.csv, summary.csv/json, report.md/html."""
    from simulator.app.compare.backends import BackendError, check_ray_address, ray_module
    from simulator.app.compare.plan import PlanError, build_plan, check_seeds, parse_planner_list
    from simulator.scenario import ScenarioError, load_scenario

    try:
        names = parse_planner_list(planners)
        check_seeds(seeds)
        if workers is not None and workers < 1:
            raise PlanError(f"--workers {workers}: need at least 1 worker")
        if backend not in ("local", "ray"):
            raise PlanError(f"--backend {backend!r}: choose local or ray")
        if ray_address and backend != "ray":
            raise PlanError("--ray-address only applies with --backend ray")
        check_ray_address(ray_address)
        if retry_failed and not resume:
            raise PlanError("--retry-failed only applies with --resume")
        if reference is None:
            reference = "tsp" if "tsp" in names else names[0]
        elif reference not in names:
            raise PlanError(f"--reference {reference}: not among --planners ({', '.join(names)})")
        loaded = [(p, load_scenario(p)) for p in scenarios]
        plan = build_plan(loaded, names, seeds)
        if backend == "ray":
            ray_module()
        if out.exists() and not out.is_dir():
            raise PlanError(f"--out {out}: exists and is not a folder")
        lock = _lock_out(out)  # held until this process ends
    except (PlanError, ScenarioError) as e:
        fail(str(e))
    _warn_unavailable(names)

    try:
        result = _run(plan, out, backend, workers, ray_address, resume, retry_failed, quiet)
    except PlanError as e:
        fail(str(e))
    except BackendError as e:
        fail(f"{e}. Finished episodes are saved under {out / 'episodes'}; rerun with --resume to continue.", 1)
    except (KeyboardInterrupt, SystemExit) as e:  # Ctrl-C, or SIGTERM (simulator/app/entry.py: exit 143)
        terminated = isinstance(e, SystemExit)
        if terminated and e.code != TERMINATED:
            raise
        from simulator.app.compare.store import EpisodeStore

        fail(f"{'terminated' if terminated else 'interrupted'}; {EpisodeStore(out).count()} finished episodes are "
             f"saved under {out / 'episodes'}; rerun the same command with --resume to run only the missing ones.",
             TERMINATED if terminated else INTERRUPTED)
    except OSError as e:
        fail(f"--out {out}: cannot write the results: {e}", 1)

    from simulator.app.compare.publish import publish

    try:
        published = publish(out, plan, result.records, reference)
    except OSError as e:
        fail(f"--out {out}: cannot write the report: {e}", 1)
    except KeyboardInterrupt:  # every file is whole, but the set may mix this run's and the last one's
        fail(f"interrupted while writing the results; every episode is saved under {out / 'episodes'}; "
             "rerun the same command with --resume to write them all again.", INTERRUPTED)
    os.close(lock)  # the results are written: another sweep may use the folder
    failed = result.failed
    msg = f"{len(result.records)} episodes ({result.ran} run now, {result.reused} from an earlier run), {len(failed)} failed"
    if failed:
        msg += " (see report.md, 'Failed episodes')"
    err_console.print(msg, highlight=False, soft_wrap=True)
    if not quiet:
        err_console.print("wrote " + ", ".join(str(p) for p in published.paths), highlight=False, soft_wrap=True)
    if published.problems:  # everything else is written; exit 1 so a script notices the gap
        n = len(published.problems)
        fail(f"the report is incomplete: could not draw {n} item(s) (noted as 'could not draw' in report.md and "
             f"report.html; results.csv and summary.json are complete): " + "; ".join(published.problems), 1)


def _lock_out(out: Path) -> int:
    """An exclusive lock on the ``out`` folder itself (flock on its descriptor: no file is added to
    it) for this sweep: two sweeps writing one folder both said they succeeded while one's results
    were overwritten (a review found it). Returns the descriptor, held until the process ends."""
    import fcntl

    from simulator.app.compare.plan import PlanError

    try:
        out.mkdir(parents=True, exist_ok=True)
        fd = os.open(out, os.O_RDONLY | os.O_DIRECTORY)
    except OSError as e:
        raise PlanError(f"--out {out}: cannot use the folder ({e.strerror or e})") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise PlanError(f"--out {out}: another collector-sim compare is writing this folder; wait for it, "
                        "or choose another folder") from None
    return fd


def _warn_unavailable(names: list[str]) -> None:
    from planners.registry import planner_names, split_spec

    known = set(planner_names())
    missing = [n for n in names if ":" not in n and split_spec(n)[0] not in known]
    if missing:
        err_console.print(
            f"[yellow]warning:[/] planner(s) {escape(', '.join(missing))} not available (known: {', '.join(sorted(known))}); "
            "their episodes will be reported as failed.",
            markup=True, highlight=False, soft_wrap=True,
        )


def _run(plan, out, backend, workers, ray_address, resume, retry_failed, quiet):
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from simulator.app.compare.sweep import run_sweep

    if quiet or not sys.stderr.isatty():
        return run_sweep(plan, out, backend=backend, workers=workers, ray_address=ray_address,
                         resume=resume, retry_failed=retry_failed)
    with Progress(
        TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("[red]{task.fields[failed]} failed"),
        TimeElapsedColumn(), TimeRemainingColumn(), console=err_console, transient=False,
    ) as progress:
        task = progress.add_task("episodes", total=len(plan.specs), failed=0)
        failed = 0

        def started(reused: int, todo: int) -> None:
            progress.update(task, completed=reused, description=f"episodes ({reused} resumed)" if reused else "episodes")

        def finished(record: dict) -> None:
            nonlocal failed
            failed += record["status"] != "ok"
            progress.update(task, advance=1, failed=failed)

        return run_sweep(plan, out, backend=backend, workers=workers, ray_address=ray_address, resume=resume,
                         retry_failed=retry_failed, on_start=started, on_episode=finished)
