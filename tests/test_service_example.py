"""examples/external_sim.py: self-contained (imports none of our packages), speaks the service's
schema, and really runs a loop of moves against the real service, single and batched."""

from __future__ import annotations

import ast
import importlib.util
import json
import subprocess
import sys

import pytest

from service.testing import ROOT
from tests.service_support import shared_svc  # noqa: F401
from simulator.observation import Observation

EXAMPLE = ROOT / "examples" / "external_sim.py"


@pytest.fixture(scope="module")
def svc(shared_svc):
    return shared_svc


def test_the_example_imports_only_the_standard_library_and_httpx():
    tree = ast.parse(EXAMPLE.read_text())
    modules = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    modules |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    modules.discard("__future__")
    stdlib = set(sys.stdlib_module_names)
    assert modules - stdlib == {"httpx"}, modules
    assert not modules & {"simulator", "planners", "service"}


def test_the_example_builds_valid_observations():
    spec = importlib.util.spec_from_file_location("external_sim", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    world = mod.World(horizon_s=600)
    for move in ["north"] * 3 + ["east"] * 4 + ["hover"]:
        obs = Observation.model_validate_json(json.dumps(world.observation()))
        assert obs.position == world.position
        world.apply(move)


@pytest.mark.parametrize("extra", [[], ["--batch", "3", "--planner", "tsp"]])
def test_the_example_runs_against_the_service(svc, extra):
    r = subprocess.run([sys.executable, str(EXAMPLE), "--url", svc.url, "--slots", "150", *extra],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    worlds = summary["worlds"]
    assert summary["slots"] == 150 and summary["depleted"] == 0
    assert sum(summary["moves"].values()) == 150 * worlds
    assert summary["collected_bits"] > 0


def test_the_example_reports_an_unreachable_service(tmp_path):
    from service.testing import free_port

    r = subprocess.run([sys.executable, str(EXAMPLE), "--url", f"http://127.0.0.1:{free_port()}", "--slots", "5"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode != 0 and "cannot reach the planner service" in r.stderr
    assert "Traceback" not in r.stderr


def test_the_readme_request_gets_the_readme_response(svc):
    import re

    import httpx

    text = (ROOT / "README.md").read_text()
    section = text[text.index("## Planner service"):]
    request, response = (json.loads(b) for b in re.findall(r"```json\n(.*?)```", section, re.S)[:2])
    assert httpx.post(svc.url + "/v1/next-move", json=request).json() == response
