"""One real service process (uvicorn on loopback, started as ``python -m service`` starts it) shared
by the service test modules, with test planners that fail to load, fail to decide, misbehave or
keep memory, and small limits the tests can reach.

A module imports the fixtures it uses (``from tests.service_support import shared_svc``). pytest
makes one fixture per importing module, so the process itself is kept here: the first module to ask
starts it, the end of the test session stops it (by its own pid, ServiceProcess.stop).
"""

from __future__ import annotations

import json
import random
import textwrap

import httpx
import pytest

from planners.registry import planner_names
from service.testing import ServiceProcess, sample_observations

TEST_PLANNERS = textwrap.dedent('''
    import json
    from pathlib import Path

    from planners.base import Planner
    from planners.greedy import GreedyPlanner
    from simulator.observation import Decision

    CYCLE = ["north", "east", "south", "west"]


    class BrokenPlanner(Planner):
        name = "broken"
        description = "fails to load"

        def __init__(self):
            raise OSError("checkpoint /nowhere/model.safetensors: no such file")

        def decide(self, obs):
            raise AssertionError("never built")


    class FaultyPlanner(Planner):
        name = "faulty"
        description = "raises while deciding"

        def decide(self, obs):
            raise RuntimeError("boom")


    class RoguePlanner(Planner):
        name = "rogue"
        description = "answers hover whatever the observation allows"

        def decide(self, obs):
            return Decision(move="hover")


    class NumpyTargetPlanner(Planner):
        name = "numpy_target"
        description = "answers its target in NumPy integers, which JSON cannot carry"

        def decide(self, obs):
            import numpy as np
            from types import SimpleNamespace

            return SimpleNamespace(move=obs.allowed_moves[0], target=[np.int64(1), np.int64(2)], target_kind="relay")


    class ExitingPlanner(Planner):
        name = "exiting"
        description = "calls sys.exit() while deciding"

        def decide(self, obs):
            import sys

            sys.exit(3)


    class CheckpointPlanner(Planner):
        name = "ckpt"
        description = "reads a JSON checkpoint from the configured path"
        learned = True
        moves = ("north", "east", "south", "west")

        def __init__(self, model_path=None):
            self.model_version = json.loads(Path(model_path).read_text())["version"]

        def decide(self, obs):
            return Decision(move=obs.allowed_moves[0])


    class LapPlanner(Planner):
        """Greedy, but every 7th move of an episode it takes the next move of a fixed cycle:
        its answers depend on how many moves it has made, so only a session reproduces it."""

        name = "lap"
        description = "greedy with a move counter"

        def __init__(self):
            self.greedy = GreedyPlanner()
            self.count = 0

        def reset(self, seed=None):
            self.count = 0

        def decide(self, obs):
            self.count += 1
            if self.count % 7 == 0:
                return Decision(move=CYCLE[(self.count // 7) % 4])
            return self.greedy.decide(obs)
''')

EXTRA = {
    "broken": "svc_test_planners:BrokenPlanner",
    "faulty": "svc_test_planners:FaultyPlanner",
    "rogue": "svc_test_planners:RoguePlanner",
    "numpy_target": "svc_test_planners:NumpyTargetPlanner",
    "exiting": "svc_test_planners:ExitingPlanner",
    "ckpt_ok": "svc_test_planners:CheckpointPlanner",
    "ckpt_corrupt": "svc_test_planners:CheckpointPlanner",
    "ckpt_missing": "svc_test_planners:CheckpointPlanner",
    "lap": "svc_test_planners:LapPlanner",
}

# Small limits the tests reach quickly; the work limits keep their defaults (docs/service.md).
LIMITS = {
    "COLLECTOR_SIM_MAX_BODY_BYTES": "300000",
    "COLLECTOR_SIM_MAX_BATCH": "50",
    "COLLECTOR_SIM_MAX_SESSIONS": "100000",
    "COLLECTOR_SIM_MAX_SESSIONS_PER_CLIENT": "100000",
    "COLLECTOR_SIM_MAX_CONNECTIONS": "300",
    "COLLECTOR_SIM_HEADER_TIMEOUT_S": "2",
    "COLLECTOR_SIM_BODY_TIMEOUT_S": "2",
    "COLLECTOR_SIM_KEEP_ALIVE_S": "2",
}


def write_test_planners(folder) -> None:
    (folder / "svc_test_planners.py").write_text(TEST_PLANNERS)


_shared: dict = {}


def _start_shared(tmp) -> ServiceProcess:
    write_test_planners(tmp)
    (tmp / "good.json").write_text(json.dumps({"version": "ckpt-7"}))
    (tmp / "corrupt.json").write_bytes(b"\x00\x01not json")
    assert "dqn" in planner_names(), "the dqn planner is not registered"
    env = {
        "COLLECTOR_SIM_EXTRA_PLANNERS": json.dumps(EXTRA),
        "COLLECTOR_SIM_PLANNER_MODELS": json.dumps({
            "ckpt_ok": str(tmp / "good.json"),
            "ckpt_corrupt": str(tmp / "corrupt.json"),
            "ckpt_missing": str(tmp / "missing.json"),
        }),
        "COLLECTOR_SIM_DQN_MODEL_PATH": str(tmp / "corrupt.json"),  # the DQN's own path, pointed at a bad file
        **LIMITS,
    }
    svc = ServiceProcess(env=env, extra_pythonpath=[tmp])
    svc.tmp = tmp
    return svc


@pytest.fixture(scope="session")
def shared_svc(tmp_path_factory, request):
    if "svc" not in _shared:
        _shared["svc"] = _start_shared(tmp_path_factory.mktemp("service"))
        request.session.config.add_cleanup(_stop_shared)
    return _shared["svc"]


def _stop_shared() -> None:
    svc = _shared.pop("svc", None)
    if svc is not None:
        svc.stop()


@pytest.fixture(scope="session")
def shared_observations():
    if "observations" not in _shared:
        _shared["observations"] = sample_observations(count=40, horizon_s=30000)
    return _shared["observations"]


@pytest.fixture(scope="module")
def client(shared_svc):
    """An HTTP client of the shared service (for the module that imports it)."""
    with httpx.Client(base_url=shared_svc.url, timeout=60) as c:
        yield c


@pytest.fixture(scope="module")
def base(shared_observations) -> dict:
    """The first shared observation as JSON."""
    return shared_observations[0].model_dump(mode="json")


def body(planner: str, obs, **extra) -> dict:
    return {"planner": planner, "observation": obs.model_dump(mode="json"), **extra}


def one_obs_batch(planner: str, obs) -> dict:
    return {"planner": planner, "observations": [obs.model_dump(mode="json")]}


def issue_locs(response: httpx.Response) -> list[list]:
    assert response.status_code == 422, response.text
    return [issue["loc"] for issue in response.json()["detail"]]


def layout(obs: dict, relays: int, grid: int, range_cells: float, safe_spots: int = 2, seed: int = 0) -> dict:
    """``obs`` (a JSON observation) with a random layout of the given size."""
    r = random.Random(seed)
    d = json.loads(json.dumps(obs))
    d.update(grid_size=grid, range_cells=range_cells, position=[0, 0])
    d["relays"] = {"id": list(range(relays)), "x": [r.randrange(grid) for _ in range(relays)],
                   "y": [r.randrange(grid) for _ in range(relays)], "buffered_bits": [1000.0] * relays,
                   "capacity_bits": [1e6] * relays, "collected_bits": [0.0] * relays,
                   "last_collected_s": [None] * relays, "last_visited_s": [None] * relays}
    d["safe_spots"] = [[r.randrange(grid), r.randrange(grid)] for _ in range(safe_spots)]
    return d
