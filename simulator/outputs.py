"""An episode's files: metrics.json, trace.csv, scenario.json, the two pictures and replay.html, each
written atomically."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

from simulator import atomic
from simulator.model import Simulation
from simulator.trace import TRACE_FIELDS as TRACE_COLUMNS

CSV_DECIMALS = {"time_s": ".3f", "energy_j": ".3f", "reward": ".4f"}


def metrics_json(metrics: dict) -> str:
    return json.dumps(metrics, indent=2, sort_keys=True, allow_nan=False) + "\n"  # strict JSON: no NaN/Infinity


def trace_csv(sim: Simulation) -> str:
    """trace.csv: the header, then a row per trace row; times and energies to three decimals,
    rewards to four, ``refused`` as 0/1."""
    t = sim.trace
    columns = []
    for name in TRACE_COLUMNS:
        values = getattr(t, name)  # a list of Python values, read column by column
        if name in CSV_DECIMALS:
            spec = CSV_DECIMALS[name]
            values = [format(v, spec) for v in values]
        elif name == "refused":
            values = [int(v) for v in values]
        columns.append(values)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(TRACE_COLUMNS)
    w.writerows(zip(*columns))
    return buf.getvalue()


PICTURES = ("trajectory.png", "timeline.png", "replay.html")  # written only with plots


def write_episode(sim: Simulation, metrics: dict, out: Path, plots: bool = True) -> list[Path]:
    """Write the episode's files into ``out``, each atomically. Into the folder of an earlier
    episode (it holds a metrics.json), that episode's pictures and replay are removed first, so
    the folder never mixes two runs: not without plots, nor when writing them fails or is
    interrupted (the pictures are the last files written); the other files are replaced."""
    metrics_text = metrics_json(metrics)  # before anything is written: a NaN fails here
    out.mkdir(parents=True, exist_ok=True)
    if (out / "metrics.json").is_file():
        for name in PICTURES:
            (out / name).unlink(missing_ok=True)
    atomic.write_text(out / "metrics.json", metrics_text)
    atomic.write_text(out / "trace.csv", trace_csv(sim))
    atomic.write_text(out / "scenario.json", sim.scenario.model_dump_json(indent=2) + "\n")  # replay reads it
    written = [out / "metrics.json", out / "trace.csv", out / "scenario.json"]
    if plots:
        from simulator.plots import plot_timeline, plot_trajectory
        from simulator.replay import write_replay

        plot_trajectory(sim, out / "trajectory.png")
        plot_timeline(sim, out / "timeline.png")
        written += [out / "trajectory.png", out / "timeline.png", write_replay(out, sim=sim)]
    return written
