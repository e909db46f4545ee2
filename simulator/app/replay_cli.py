"""``collector-sim replay RUN_DIR``: rebuild a run's replay.html from its trace.csv and metrics.json."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Optional

import typer

from rich.markup import escape

from simulator.app.console import MAX_PACKETS_HELP, MAX_SLOTS_HELP, budget_limits, console, err_console, fail, scenario_or_exit


def replay(
    run_dir: Path = typer.Argument(..., help="a run folder (metrics.json, trace.csv) written by `collector-sim run`"),
    scenario: Optional[Path] = typer.Option(
        None, "--scenario", help="the run's scenario file (default: RUN_DIR/scenario.json); the run's seed is applied"
    ),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="the page to write (default RUN_DIR/replay.html)"),
    max_frames: Optional[int] = typer.Option(
        None, "--max-frames", min=100, help="decimate to at most this many frames (default: 20,000, fewer for many relays)"
    ),
    max_packets: Optional[float] = typer.Option(None, "--max-packets", help=MAX_PACKETS_HELP),
    max_slots: Optional[float] = typer.Option(None, "--max-slots", help=MAX_SLOTS_HELP),
) -> None:
    """Write replay.html: the episode animated on the grid, one self-contained page (docs/replay.md)."""
    from simulator.replay import ReplayError, ReplayWarning, write_replay

    if not run_dir.is_dir():
        fail(f"{run_dir}: not a run folder (expected a folder with metrics.json and trace.csv)")
    limits = budget_limits(max_packets, max_slots)
    s = scenario_or_exit(scenario, limits=limits) if scenario is not None else None
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ReplayWarning)
            path = write_replay(run_dir, s, out=out, max_frames=max_frames, limits=limits)
    except ReplayError as e:
        fail(str(e))
    except OSError as e:
        fail(f"--out {out or run_dir / 'replay.html'}: cannot write the page: {e.strerror or e}")
    except (ValueError, TypeError, LookupError, AttributeError, ArithmeticError, RecursionError, MemoryError) as e:
        # a folder edited by hand (a metrics field of the wrong type, a value out of range, ...)
        fail(f"{run_dir}: cannot replay this run folder: {type(e).__name__}: {e}")
    for w in caught:
        err_console.print(f"[yellow]warning:[/] {escape(str(w.message))}", markup=True, highlight=False, soft_wrap=True)
    console.print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB)", highlight=False)
