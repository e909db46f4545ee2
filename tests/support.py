"""Helpers shared by the test modules: shortened copies of the shipped scenarios and the two ways
to run the console script (in-process through typer's CliRunner, or as a real subprocess where a
process boundary is the point: signals, PYTHONPATH plugins, no traceback on stderr)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import yaml
from typer.testing import CliRunner

ROOT = Path(__file__).resolve().parent.parent
_EXE = ROOT / ".venv" / "bin" / "collector-sim"
CLI = [str(_EXE)] if _EXE.exists() else [sys.executable, "-m", "simulator.app.cli"]


def short_copy(tmp_path: Path, shipped: str, horizon_s: float = 1800, *, name: str | None = None,
               seed: int | None = None) -> Path:
    """A copy of ``scenarios/<shipped>`` (``diurnal`` or ``diurnal.yaml``) with a shorter horizon,
    optionally renamed or reseeded, written into ``tmp_path``."""
    stem = Path(shipped).stem
    data = yaml.safe_load((ROOT / "scenarios" / f"{stem}.yaml").read_text())
    data["horizon_s"] = horizon_s
    if name is not None:
        data["name"] = name
    if seed is not None:
        data["seed"] = seed
    path = tmp_path / f"{name or stem}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def run_cli(*args, env=None, timeout: float = 120) -> subprocess.CompletedProcess:
    """``collector-sim ARGS`` as a subprocess from the repository root."""
    return subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True, timeout=timeout, cwd=ROOT, env=env)


def invoke(*args):
    """``collector-sim ARGS`` in-process (typer's CliRunner): exit_code, stdout and stderr."""
    from simulator.app.cli import app

    return CliRunner().invoke(app, [str(a) for a in args])


def greedy_visited(seed: int, count: int, most_steps: int) -> list:
    """One observation from each of ``count`` random training worlds (UAV and UGV, hover and not):
    where greedy is after 1..``most_steps`` slots (a reachable state, drawn by ``seed``)."""
    import numpy as np

    from planners.dqn.worlds import random_world
    from planners.greedy import GreedyPlanner
    from simulator.model import Simulation

    rng = np.random.default_rng(seed)
    greedy, out = GreedyPlanner(), []
    for _ in range(count):
        sim = Simulation(random_world(rng, horizon_s=7200.0), None, record=False)
        obs = sim.begin()
        for _ in range(int(rng.integers(1, most_steps))):
            later = sim.step(greedy.decide(obs).move)
            if later is None:
                break
            obs = later
        out.append(obs)
    return out
