"""The Ray backend runs the same sweep as the local pool, with identical results (local Ray, 2 CPUs)."""

from __future__ import annotations

from pathlib import Path

import pytest

from simulator.app.compare.plan import build_plan
from simulator.app.compare.publish import publish
from simulator.app.compare.sweep import run_sweep
from simulator.scenario import load_scenario

ray = pytest.importorskip("ray", reason="the optional extra collector-sim[ray] is not installed")
ROOT = Path(__file__).resolve().parents[1]


def test_ray_backend_equals_local(tmp_path, monkeypatch):
    """Also when an episode kills its worker: on Ray it is retried once (RAY_RETRIES), kills the
    retry's worker too and fails as WorkerDied, exactly as the local pool records it."""
    monkeypatch.setenv("PYTHONPATH", str(ROOT))  # the local Ray's workers import the double
    paths = []
    for shipped in ("static.yaml", "migration.yaml"):
        text = (ROOT / "scenarios" / shipped).read_text().splitlines()
        p = tmp_path / shipped
        p.write_text("\n".join("horizon_s: 1800" if ln.startswith("horizon_s:") else ln for ln in text) + "\n")
        paths.append(p)
    suicidal = "tests.test_compare_doubles:SuicidalPlanner"  # exits its process on odd seeds
    plan = build_plan([(p, load_scenario(p)) for p in paths], ["greedy", "tsp", "no_such_planner", suicidal], 3)
    local, on_ray = tmp_path / "local", tmp_path / "ray"
    a = run_sweep(plan, local, workers=2)
    b = run_sweep(plan, on_ray, backend="ray", workers=2)
    assert b.ran == len(plan.specs) and not ray.is_initialized()  # it started its own Ray and stopped it
    assert {r["pid"] for r in a.records if "pid" in r}.isdisjoint({r["pid"] for r in b.records if "pid" in r})
    publish(local, plan, a.records, "tsp")
    publish(on_ray, plan, b.records, "tsp")
    for name in ("results.csv", "summary.csv", "summary.json", "report.md"):
        assert (on_ray / name).read_text() == (local / name).read_text(), name
    died = [s for s in plan.specs if s.planner == suicidal and s.seed % 2 == 1]
    assert died and sum(r["status"] == "failed" for r in b.records) == 2 * 3 + len(died)
    assert sorted(r["seed"] for r in b.records if r["error"] and r["error"].startswith("WorkerDied")) == \
        sorted(s.seed for s in died)

@pytest.mark.parametrize("address, code, says", [
    ("headnode", 2, "--ray-address 'headnode': expected HOST:PORT"),
    ("127.0.0.1:{free}", 1, "nothing answers at --ray-address 127.0.0.1:{free}"),
])
def test_a_bad_or_dead_ray_address_is_one_clear_error(tmp_path, address, code, says):
    """A typo in --ray-address fails at once (Ray itself would retry connecting for minutes)."""
    from tests.ray_cluster import free_port
    from tests.support import run_cli, short_copy

    port = str(free_port())  # nothing listens there
    address, says = address.replace("{free}", port), says.replace("{free}", port)
    r = run_cli("compare", short_copy(tmp_path, "static.yaml", 300), "--planners", "greedy", "--seeds", 1,
                "--out", tmp_path / "o", "-q", "--backend", "ray", "--ray-address", address, timeout=60)
    assert r.returncode == code and says in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and not list((tmp_path / "o").glob("episodes/*.json"))


def test_an_episode_ray_kills_for_memory_is_a_failed_episode_not_an_endless_retry(tmp_path):
    from simulator.app.compare.backends import _ray_record

    spec = build_plan([(p := ROOT / "scenarios" / "static.yaml", load_scenario(p))], ["greedy"], 1).specs[0]

    class KilledForMemory:  # what ray.get raises once Ray's memory monitor has killed the task
        exceptions = ray.exceptions

        @staticmethod
        def get(ref):
            raise ray.exceptions.OutOfMemoryError("task killed: the node is low on memory")

    record = _ray_record(KilledForMemory, None, spec)  # it was a BackendError: the sweep stopped
    assert record["status"] == "failed" and record["error"].startswith("WorkerDied") and "out of memory" in record["error"]
