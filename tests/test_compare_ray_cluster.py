"""`compare --backend ray --ray-address` against a real two-node Ray cluster started with the Ray
CLI (`ray start --head`, then `ray start --address` for a second node on this machine; see
tests/ray_cluster.py): every output file is byte-identical to the local backend's, the episodes
ran on both nodes, and `--resume` on the cluster runs only what is missing.

The per-episode JSON files differ only in the fields that are run-specific by design: the worker's
pid, wall and CPU time, and the sweep's run id (RUN_SPECIFIC); everything else is compared byte
for byte."""

from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path

import pytest

from tests.cluster_probe import PROBE_DIR_VAR, read_notes
from tests.ray_cluster import LocalRayCluster, RayUnavailable
from tests.support import CLI, ROOT, run_cli, short_copy

pytest.importorskip("ray", reason="the optional extra collector-sim[ray] is not installed")
pytestmark = pytest.mark.xdist_group("ray_cluster")  # one cluster at a time on the 2-core machine

RUN_SPECIFIC = {"pid", "wall_s", "cpu_s", "run_id"}
PLANNERS = "tests.cluster_probe:ProbedGreedy,tests.cluster_probe:ProbedTSP"


@pytest.fixture(scope="module")
def scenarios(tmp_path_factory):
    d = tmp_path_factory.mktemp("scenarios")
    return [short_copy(d, "static.yaml", 900), short_copy(d, "migration.yaml", 900)]


class Sweep:
    """``collector-sim compare`` started in the background (it runs while the cluster starts)."""

    def __init__(self, scenarios, out: Path, env: dict, *extra):
        self.out = out
        self.log = out.with_suffix(".log")
        with open(self.log, "w") as log:
            self.proc = subprocess.Popen([*CLI, "compare", *map(str, scenarios), "--planners", PLANNERS, "--seeds", "2",
                                          "--out", str(out), "--quiet", *extra], cwd=ROOT, env=env,
                                         stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT)

    def result(self, timeout: float = 180) -> Path:
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        assert self.proc.returncode == 0, self.log.read_text()
        return self.out


@pytest.fixture(scope="module")
def local_sweep(scenarios, tmp_path_factory):
    d = tmp_path_factory.mktemp("local")
    (d / "probe").mkdir()
    env = {**os.environ, "PYTHONPATH": str(ROOT), PROBE_DIR_VAR: str(d / "probe")}
    sweep = Sweep(scenarios, d / "out", env, "--workers", "2")
    sweep.probe_dir = d / "probe"
    yield sweep
    if sweep.proc.poll() is None:
        sweep.proc.kill()
        sweep.proc.wait()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    probe = tmp_path_factory.mktemp("node_probe")
    node_env = {"PYTHONPATH": str(ROOT), PROBE_DIR_VAR: str(probe)}  # what each node's workers import and note
    try:
        c = LocalRayCluster.start(nodes=2, node_env=node_env)
    except RayUnavailable as e:
        pytest.skip(f"Ray cannot start a cluster on this machine: {e}")
    c.probe_dir = probe
    try:
        yield c
    finally:
        left = c.stop()
        assert not left, f"processes of the Ray cluster outlived it (killed now): {left}"


def compare(scenarios, out: Path, env: dict, *extra):
    r = run_cli("compare", *scenarios, "--planners", PLANNERS, "--seeds", 2, "--out", out, "--quiet", *extra,
                env=env, timeout=180)
    assert r.returncode == 0, r.stderr
    return r


def tree(out: Path) -> dict[str, bytes]:
    """Every file under ``out`` by relative path; episode JSONs without their run-specific fields."""
    files = {}
    for p in sorted(out.rglob("*")):
        if p.is_file():
            data = p.read_bytes()
            if p.parent.name == "episodes" and p.suffix == ".json":
                record = json.loads(data)
                assert RUN_SPECIFIC <= record.keys() or record["status"] != "ok", p.name
                kept = {k: v for k, v in record.items() if k not in RUN_SPECIFIC}
                data = json.dumps(kept, indent=1, sort_keys=True).encode()
            files[str(p.relative_to(out))] = data
    return files


def episode_records(out: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted((out / "episodes").glob("*.json"))]


def test_sweep_on_a_two_node_cluster_is_byte_identical_to_local_and_resumes(scenarios, local_sweep, cluster, tmp_path):
    env = {**cluster.env, "PYTHONPATH": str(ROOT)}
    on_ray = tmp_path / "ray"
    r = compare(scenarios, on_ray, env, "--backend", "ray", "--ray-address", cluster.address)
    assert "8 episodes (8 run now, 0 from an earlier run), 0 failed" in r.stderr
    local = local_sweep.result()

    a, b = tree(local), tree(on_ray)
    assert sorted(a) == sorted(b)
    assert {"results.csv", "summary.csv", "summary.json", "report.md", "report.html", "sweep.json"} <= set(a)
    assert sum(k.startswith("episodes/") and k.endswith(".json") for k in a) == 8
    assert [k for k in a if a[k] != b[k]] == []
    summary = json.loads(a["summary.json"])
    assert summary  # a real summary, not two empty files

    # The episodes ran on the cluster, on both of its nodes, not in the driver or the local pool.
    notes = read_notes(cluster.probe_dir)
    assert sorted(n["seed"] for n in notes) == sorted(n["seed"] for n in read_notes(local_sweep.probe_dir))
    assert {n["node"] for n in notes} == set(cluster.node_ids)
    assert {n["node"] for n in read_notes(local_sweep.probe_dir)} == {None}
    ray_pids = {r["pid"] for r in episode_records(on_ray)}
    assert ray_pids == {n["pid"] for n in notes}
    assert ray_pids.isdisjoint(r["pid"] for r in episode_records(local))

    # Resume on the cluster: only the episodes whose files are gone run again, same outputs.
    lost = sorted((on_ray / "episodes").glob("*.json"))[:3]
    for p in lost:
        p.unlink()
    r = compare(scenarios, on_ray, env, "--backend", "ray", "--ray-address", cluster.address, "--resume")
    assert "8 episodes (3 run now, 5 from an earlier run), 0 failed" in r.stderr
    assert tree(on_ray) == a
    assert len({r["run_id"] for r in episode_records(on_ray)}) == 2


def test_a_driver_without_the_cluster_token_gets_a_clear_error(cluster, tmp_path):
    scenario = short_copy(tmp_path, "static.yaml", 300)
    env = {k: v for k, v in cluster.env.items() if k != "RAY_AUTH_TOKEN_PATH"}
    env["HOME"] = str(tmp_path)  # no ~/.ray/auth_token there
    r = run_cli("compare", scenario, "--planners", "greedy", "--seeds", 1, "--out", tmp_path / "o", "--quiet",
                "--backend", "ray", "--ray-address", cluster.address, env=env, timeout=180)
    assert r.returncode == 1, r.stderr
    assert f"could not start or reach Ray at {cluster.address}" in r.stderr and "token" in r.stderr
    assert "Traceback" not in r.stderr


def test_losing_a_worker_node_mid_sweep_changes_no_result(scenarios, local_sweep, cluster, tmp_path):
    """The worker node dies (its process group SIGKILLed, like a machine gone) while one of its
    episodes runs: Ray retries that task on the head, the sweep completes, the outputs are the
    local backend's. Runs last: the cluster has one node afterwards."""
    head, worker = cluster.node_ids
    hold = cluster.probe_dir / f"hold-{worker}"  # the next episode on the worker node waits there
    for old in cluster.probe_dir.glob("*.jsonl"):  # notes of the sweeps before this one
        old.unlink()
    hold.touch()
    env = {**cluster.env, "PYTHONPATH": str(ROOT)}
    sweep = Sweep(scenarios, tmp_path / "ray", env, "--backend", "ray", "--ray-address", cluster.address)
    deadline = time.monotonic() + 120
    while hold.exists():
        assert sweep.proc.poll() is None and time.monotonic() < deadline, "no episode started on the worker node"
        time.sleep(0.05)
    held = [n for n in read_notes(cluster.probe_dir) if n["node"] == worker][-1]
    cluster.lose_node(1)
    out = sweep.result()

    assert tree(out) == tree(local_sweep.result())
    again = [n for n in read_notes(cluster.probe_dir)
             if (n["planner"], n["seed"]) == (held["planner"], held["seed"]) and n["node"] == head]
    assert again, f"the episode held on the lost node ({held}) did not rerun on the head"
