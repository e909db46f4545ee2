"""The sweep plan: every scenario x planner x seed episode, with paired seeds.

Seed rule (documented in docs/compare.md): episode ``i`` (0-based) of a scenario uses
``scenario.seed + i``, for every planner. So planners are compared on the same traffic, the same
relay draws and the same migrations, and sweep episode ``i`` is reproduced on its own by
``collector-sim run SCENARIO --planner P --seed <scenario.seed + i>``.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path

from simulator.scenario import Scenario
from simulator.scenario_limits import MAX_SEED

PLANNER_NAME = re.compile(r"^[A-Za-z0-9_.-]+(:[A-Za-z_][A-Za-z0-9_]*)?(@[A-Za-z0-9_./-]+)?$")


class PlanError(ValueError):
    """Bad sweep input (planner list, seeds, scenarios); the message is for the user."""


def sweep_seeds(scenario: Scenario, n: int) -> list[int]:
    """The seeds of a scenario's sweep: ``scenario.seed + i`` for ``i`` in ``0..n-1``."""
    return [scenario.seed + i for i in range(n)]


def scenario_sha(scenario: Scenario) -> str:
    """Fingerprint of a scenario's content apart from its seed (so edits invalidate --resume)."""
    return hashlib.sha256(scenario.with_seed(0).model_dump_json().encode()).hexdigest()[:16]


def parse_planner_list(text: str) -> list[str]:
    """``"greedy,tsp,dqn"`` -> names. Unknown names are allowed (their episodes fail); syntax is not."""
    names = [p.strip() for p in text.split(",")]
    if not text.strip() or any(not p for p in names):
        raise PlanError(f"--planners {text!r}: expected a comma-separated list of planner names, e.g. greedy,tsp,random")
    bad = [p for p in names if not PLANNER_NAME.match(p)]
    if bad:
        raise PlanError(
            f"--planners: {', '.join(map(repr, bad))} is not a planner name (letters, digits, '_', '.', '-', "
            "or module:Class for a planner class importable from PYTHONPATH, optionally @MODEL_FILE)"
        )
    dupes = sorted({p for p in names if names.count(p) > 1})
    if dupes:
        raise PlanError(f"--planners: {', '.join(dupes)} listed more than once")
    return names


def _safe(text: str) -> str:
    safe = re.sub(r"[^A-Za-z0-9_.-]", "_", text)
    if safe != text:
        safe += "-" + hashlib.sha1(text.encode()).hexdigest()[:6]
    return safe


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode to run. ``showcase`` episodes also render the trajectory for the report."""

    scenario: Scenario  # already carries the episode's seed
    scenario_name: str
    scenario_file: str
    sha: str
    planner: str
    seed: int
    order: tuple[int, int, int]  # (scenario index, planner index, seed index): the report order
    showcase: bool = False
    model_sha: str = ""  # digest of the planner's model files ("" for a planner without a model)

    @property
    def key(self) -> str:
        return f"{_safe(self.scenario_name)}__{_safe(self.planner)}__{self.seed}"

    def identity(self) -> dict:
        """What a stored episode must match to be reused by --resume: a scenario edit or other model
        weights under the same planner name run the episode again."""
        out = {"scenario": self.scenario_name, "planner": self.planner, "seed": self.seed, "scenario_sha": self.sha}
        if self.model_sha:
            out["model_sha"] = self.model_sha
        return out


@dataclass(frozen=True)
class SweepPlan:
    scenarios: list[tuple[str, Path, Scenario]]  # (name, file, scenario as loaded)
    planners: list[str]
    n_seeds: int
    specs: list[EpisodeSpec]

    def seeds(self, scenario_name: str) -> list[int]:
        for name, _, s in self.scenarios:
            if name == scenario_name:
                return sweep_seeds(s, self.n_seeds)
        raise KeyError(scenario_name)

    def describe(self) -> dict:
        return {
            "seed_rule": "seed of episode i = scenario.seed + i (the same for every planner)",
            "n_seeds": self.n_seeds,
            "planners": self.planners,
            "scenarios": [
                {"name": name, "file": str(path), "scenario_sha": scenario_sha(s), "seeds": sweep_seeds(s, self.n_seeds)}
                for name, path, s in self.scenarios
            ],
        }


def _model_sha(planner: str) -> str:
    """``registry.model_fingerprint``, or "" when the planner cannot be resolved here (its episodes
    then fail in the worker with the loader's own message, as before)."""
    from planners.registry import model_fingerprint

    try:
        return model_fingerprint(planner)
    except Exception:  # a module:Class plugin may raise anything on import (SyntaxError, its own errors)
        return ""


MAX_SEEDS = 10_000  # paired seeds per scenario: a sweep's plan is built in memory before any episode
MAX_EPISODES = 1_000_000  # scenarios x planners x seeds


def check_seeds(n_seeds: int) -> None:
    if not 1 <= n_seeds <= MAX_SEEDS:
        raise PlanError(f"--seeds {n_seeds}: need 1 to {MAX_SEEDS} seeds per scenario and planner")


def build_plan(scenarios: list[tuple[Path, Scenario]], planners: list[str], n_seeds: int) -> SweepPlan:
    check_seeds(n_seeds)
    if len(scenarios) * len(planners) * n_seeds > MAX_EPISODES:
        raise PlanError(f"{len(scenarios)} scenarios x {len(planners)} planners x {n_seeds} seeds: more than "
                        f"{MAX_EPISODES} episodes in one sweep; split it")
    if not planners:
        raise PlanError("--planners: the list is empty")
    names: dict[str, Path] = {}
    for path, s in scenarios:
        if s.name in names:
            raise PlanError(
                f"{path}: scenario name {s.name!r} is also the name of {names[s.name]}; results are keyed by "
                "scenario name, so give each scenario file its own name"
            )
        names[s.name] = path
        if s.seed + n_seeds - 1 > MAX_SEED:
            raise PlanError(f"{path}: its seed {s.seed} + --seeds {n_seeds} - 1 is over the largest seed, {MAX_SEED}")
    models = {p: _model_sha(p) for p in planners}
    specs = []
    for si, (path, s) in enumerate(scenarios):
        sha = scenario_sha(s)
        for pi, planner in enumerate(planners):
            for ki, seed in enumerate(sweep_seeds(s, n_seeds)):
                specs.append(
                    EpisodeSpec(
                        scenario=s.with_seed(seed), scenario_name=s.name, scenario_file=str(path), sha=sha,
                        planner=planner, seed=seed, order=(si, pi, ki), showcase=ki == 0, model_sha=models[planner],
                    )
                )
    return SweepPlan([(s.name, p, s) for p, s in scenarios], list(planners), n_seeds, specs)
