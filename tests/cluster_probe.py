"""Planners for the Ray cluster test that note which Ray node ran each episode: greedy and tsp
unchanged, plus a line ``{"node": <Ray node id or null>, "pid", "planner", "seed"}`` appended on
every ``reset`` to a file under ``$COLLECTOR_SIM_NODE_PROBE`` (one file per process). The
decisions, and so every result, are those of the planner they extend.

A file ``hold-<node id>`` in that folder holds the next episode to start on that node for
HOLD_S seconds (the file is taken by that episode), so a test can lose a node while an episode
surely runs there."""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from planners.greedy import GreedyPlanner
from planners.tsp import TSPPlanner

PROBE_DIR_VAR = "COLLECTOR_SIM_NODE_PROBE"
HOLD_S = 20.0


def ray_node_id() -> str | None:
    """The Ray node this process runs on, or None outside a Ray worker (ray is then not imported)."""
    ray = sys.modules.get("ray")
    if ray is None or not ray.is_initialized():
        return None
    return ray.get_runtime_context().get_node_id()


def note_episode(planner, seed) -> None:
    folder = os.environ.get(PROBE_DIR_VAR)
    if not folder:
        return
    node = ray_node_id()
    line = json.dumps({"node": node, "pid": os.getpid(), "planner": type(planner).__name__, "seed": seed})
    with open(Path(folder) / f"{os.getpid()}.jsonl", "a") as f:
        f.write(line + "\n")
    try:
        os.remove(Path(folder) / f"hold-{node}")  # only one episode takes the hold
    except FileNotFoundError:
        return
    time.sleep(HOLD_S)


def read_notes(folder: Path) -> list[dict]:
    return [json.loads(line) for p in sorted(Path(folder).glob("*.jsonl")) for line in p.read_text().splitlines()]


class ProbedGreedy(GreedyPlanner):
    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        note_episode(self, seed)


class ProbedTSP(TSPPlanner):
    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        note_episode(self, seed)
