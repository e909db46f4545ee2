"""Planners for the Ray cluster test that note which Ray node ran each episode: greedy and tsp
unchanged, plus a line ``{"node": <Ray node id or null>, "pid": ..., "seed": ...}`` appended on
every ``reset`` to a file under ``$COLLECTOR_SIM_NODE_PROBE`` (one file per process). The
decisions, and so every result, are those of the planner they extend."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from planners.greedy import GreedyPlanner
from planners.tsp import TSPPlanner

PROBE_DIR_VAR = "COLLECTOR_SIM_NODE_PROBE"


def ray_node_id() -> str | None:
    """The Ray node this process runs on, or None outside a Ray worker (ray is then not imported)."""
    ray = sys.modules.get("ray")
    if ray is None or not ray.is_initialized():
        return None
    return ray.get_runtime_context().get_node_id()


def note_episode(seed) -> None:
    folder = os.environ.get(PROBE_DIR_VAR)
    if folder:
        line = json.dumps({"node": ray_node_id(), "pid": os.getpid(), "seed": seed})
        with open(Path(folder) / f"{os.getpid()}.jsonl", "a") as f:
            f.write(line + "\n")


def read_notes(folder: Path) -> list[dict]:
    return [json.loads(line) for p in sorted(Path(folder).glob("*.jsonl")) for line in p.read_text().splitlines()]


class ProbedGreedy(GreedyPlanner):
    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        note_episode(seed)


class ProbedTSP(TSPPlanner):
    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        note_episode(seed)
