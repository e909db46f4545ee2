"""The ``collector-sim`` command line."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path
from typing import Optional

import typer
from rich.markup import escape
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table
from rich.text import Text

from service.cli import serve
from simulator.app.compare.cli import compare
from simulator.app.console import MAX_PACKETS_HELP, MAX_SLOTS_HELP, budget_limits, console, err_console, fail, scenario_or_exit
from simulator.app.floor import floor
from simulator.app.replay_cli import replay
from simulator.app.train_cli import train
from simulator.app.worlds_cli import worlds
from simulator.scenario import Scenario

app = typer.Typer(add_completion=False, no_args_is_help=True, help="Mobile data collection in cluster-based IoT networks.")

DEFAULT_PLANNER = "dqn-target"  # the best planner on the validation worlds (docs/dqn.md, "Results")
_SAFE = re.compile(r"[^A-Za-z0-9._:-]")  # a planner name in the default output folder's name


def summary_table(m: dict, title: str) -> Table:
    table = Table(title=title, show_header=True, header_style="bold")
    table.add_column("metric")
    table.add_column("value", justify="right")
    rows = [
        ("data generated (Mbit)", f"{m['data_generated_bits'] / 1e6:.3f}"),
        ("data collected (Mbit)", f"{m['data_collected_bits'] / 1e6:.3f}"),
        ("data dropped (Mbit)", f"{m['data_dropped_bits'] / 1e6:.3f}"),
        ("data still buffered (Mbit)", f"{m['data_buffered_bits'] / 1e6:.3f}"),
        ("collection ratio", f"{m['collection_ratio']:.4f}"),
        ("energy used (kJ)", f"{m['energy_used_j'] / 1e3:.1f}"),
        ("bits per joule", f"{m['bits_per_joule']:.2f}"),
        ("latency mean / p95 (s)", "n/a" if m["latency_mean_s"] is None else f"{m['latency_mean_s']:.0f} / {m['latency_p95_s']:.0f}"),
        ("recharges", str(m["recharges"])),
        ("distance (km)", f"{m['distance_m'] / 1e3:.1f}"),
        ("slots", str(m["slots"])),
        ("total reward", f"{m['total_reward']:.1f}"),
        ("depleted", Text("yes", style="red") if m["depleted"] else "no"),  # (the consoles read no markup)
    ]
    for k, v in rows:
        table.add_row(k, v)
    return table


@app.command()
def run(
    scenario: Path = typer.Argument(..., help="scenario YAML file"),
    planner: str = typer.Option(DEFAULT_PLANNER, "--planner", "-p", help="planner name"),
    seed: Optional[int] = typer.Option(None, "--seed", "-s", help="override the scenario's seed"),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="output folder (default runs/<scenario>-<planner>-<seed>)"),
    no_plots: bool = typer.Option(False, "--no-plots", help="skip trajectory.png, timeline.png and replay.html"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress bar or summary table"),
    planner_url: Optional[str] = typer.Option(
        None, "--planner-url", help="ask the planner service at this URL (http://HOST:PORT) for every move"
    ),
    model: Optional[Path] = typer.Option(None, "--model", help="model file for a learned planner (default: the shipped one)"),
    max_packets: Optional[float] = typer.Option(None, "--max-packets", help=MAX_PACKETS_HELP),
    max_slots: Optional[float] = typer.Option(None, "--max-slots", help=MAX_SLOTS_HELP),
) -> None:
    """Run one episode and write metrics.json, trace.csv, scenario.json, trajectory.png, timeline.png and replay.html."""
    from planners.registry import UnknownPlannerError, make_planner
    from simulator.episode import run_episode
    from simulator.model import PlannerMoveError

    from simulator.app.remote import RemotePlanner, RemotePlannerError

    s = scenario_or_exit(scenario, seed, budget_limits(max_packets, max_slots))
    if model is not None and planner_url:
        fail("--model: the planner service loads its own model (see `collector-sim serve --dqn-model`); drop --model or --planner-url")
    try:
        options = {"model": model} if model is not None else {}
        agent = RemotePlanner.connect(planner_url, planner) if planner_url else make_planner(planner, **options)
    except TypeError as e:  # its constructor refused the arguments: a model it does not take, or its own
        given = "--model" if model is not None else "--planner" if "@" in planner else None
        if given:
            fail(f"{given}: planner {planner.partition('@')[0]!r} does not take a model")
        fail(f"--planner {planner}: could not be built: {e}")
    except RemotePlannerError as e:
        fail(f"--planner-url: {e}")
    except UnknownPlannerError as e:
        fail(f"--planner: {e}")
    except (OSError, ValueError) as e:
        fail(f"--planner {planner}: could not be loaded: {e}")
    out = out or Path("runs") / f"{s.name}-{_SAFE.sub('_', planner)}-{s.seed}"
    total = int(s.horizon_s)
    try:
        if quiet:
            sim, metrics = run_episode(s, agent)
        else:
            with Progress(
                TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
                TimeRemainingColumn(), console=err_console, transient=True,
            ) as progress:
                task = progress.add_task(escape(f"{s.name} / {planner}"), total=total)

                def tick(sim_) -> None:
                    if sim_.slots % 200 == 0:
                        progress.update(task, completed=min(total, int(sim_.env.now)))

                sim, metrics = run_episode(s, agent, on_slot=tick)
    except RemotePlannerError as e:
        fail(f"--planner-url: {e}")
    except PlannerMoveError as e:  # a remote planner answered a move the scenario does not allow
        fail(f"--planner {planner}: {e}")
    except MemoryError:
        fail(f"{scenario}: the episode ran out of memory; lower the scenario's work (docs/model.md, Limits)")
    from simulator.outputs import write_episode

    from simulator.replay import ReplayError

    try:
        written = write_episode(sim, metrics, out, plots=not no_plots)
    except ReplayError as e:  # a bug, not bad input: say so plainly (the other files are written)
        fail(f"--out {out}: the replay page could not be written: {e}", 1)
    except OSError as e:
        fail(f"--out {out}: cannot write the results: {e}")
    except ValueError as e:  # a non-finite number: strict JSON refuses it rather than write "NaN"
        fail(f"{scenario}: the results are not finite numbers, nothing was written: {e}")
    if not quiet:
        console.print(summary_table(metrics, f"{s.name} / {planner} / seed {s.seed}"))
        console.print("wrote " + ", ".join(str(p) for p in written), highlight=False)


@app.command()
def validate(
    scenario: Path = typer.Argument(..., help="scenario YAML file"),
    max_packets: Optional[float] = typer.Option(None, "--max-packets", help=MAX_PACKETS_HELP),
    max_slots: Optional[float] = typer.Option(None, "--max-slots", help=MAX_SLOTS_HELP),
) -> None:
    """Check a scenario file and its work budget; print what it describes."""
    from simulator.budget import estimate

    s = scenario_or_exit(scenario, limits=budget_limits(max_packets, max_slots))
    w = estimate(s)
    console.print(
        f"{scenario}: ok - {s.name}: {s.grid.size}x{s.grid.size} grid, {s.relay_count} relays, "
        f"{sum(c.nodes * c.count for c in s.clusters)} IoT nodes, {s.mobile.platform.type}, "
        f"horizon {s.horizon_s:g} s, slot {s.slot_s:g} s; about {w.packets:.3g} packets "
        f"({w.draws:.3g} drawn), up to {w.slots:g} slots",
        highlight=False,
    )


@app.command()
def schema() -> None:
    """Print the scenario JSON schema (for editors)."""
    sys.stdout.write(json.dumps(Scenario.model_json_schema(), indent=2, allow_nan=False) + "\n")


@app.command()
def planners() -> None:
    """List the available planners."""
    from planners.registry import planner_class, planner_names

    for name in planner_names():
        try:
            cls = planner_class(name)
            console.print(f"[bold]{escape(name)}[/]: {escape(cls.description)}", markup=True, highlight=False)
        except Exception as e:  # a broken third-party plugin must not hide the others
            console.print(f"[bold]{escape(name)}[/]: [red]unavailable[/] ({escape(str(e))})", markup=True, highlight=False)


app.command("train")(train)
app.command()(compare)
app.command()(floor)
app.command()(worlds)
app.command()(replay)
app.command()(serve)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
