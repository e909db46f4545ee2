"""Remote vs in-process: with the same seed, an episode whose every move comes from the service
writes a byte-identical metrics.json (the Observation carries everything a planner needs). And
`collector-sim run --planner-url` fails cleanly (exit 2, one message, no traceback)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import httpx
import pytest
import yaml

from planners.registry import make_planner
from service.testing import ROOT, ServiceProcess
from simulator.episode import run_episode
from simulator.outputs import metrics_json
from simulator.app.remote import RemotePlanner
from simulator.scenario import load_scenario

CLI = [sys.executable, "-c", "from simulator.app.cli import main; main()"]


@pytest.fixture(scope="module")
def svc():
    with ServiceProcess(env={"COLLECTOR_SIM_PLANNERS": '["greedy", "tsp", "random", "dqn"]'}) as s:
        yield s


def short_scenario(tmp_path: Path, name: str, horizon_s: float, seed: int) -> Path:
    data = yaml.safe_load((ROOT / "scenarios" / f"{name}.yaml").read_text())
    data["horizon_s"], data["seed"] = horizon_s, seed
    path = tmp_path / f"{name}-{int(horizon_s)}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, "run", *args], cwd=ROOT, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("scenario,planner,horizon", [("diurnal", "greedy", 20000), ("migration", "tsp", 25000)])
def test_cli_remote_run_writes_identical_metrics(svc, tmp_path, scenario, planner, horizon):
    path = short_scenario(tmp_path, scenario, horizon, seed=3)
    local = run_cli(str(path), "-p", planner, "-q", "--no-plots", "-o", str(tmp_path / "local"))
    remote = run_cli(str(path), "-p", planner, "-q", "--no-plots", "-o", str(tmp_path / "remote"),
                     "--planner-url", svc.url)
    assert local.returncode == 0, local.stderr
    assert remote.returncode == 0, remote.stderr
    a, b = (tmp_path / "local" / "metrics.json").read_bytes(), (tmp_path / "remote" / "metrics.json").read_bytes()
    assert a == b
    assert (tmp_path / "local" / "trace.csv").read_bytes() == (tmp_path / "remote" / "trace.csv").read_bytes()
    assert b'"slots": ' in a and b'"recharges": 0,' not in a  # long enough to recharge at least once


# migration: past 21600 s, when its seventh relay appears (the relay set of the observation changes)
HORIZONS = {"diurnal": 12000, "migration": 24000, "burst": 12000}


@pytest.mark.parametrize("scenario", sorted(HORIZONS))
@pytest.mark.parametrize("planner", ["greedy", "tsp", "random", "dqn"])
def test_remote_planner_episode_is_identical_to_in_process(svc, tmp_path, scenario, planner):
    s = load_scenario(short_scenario(tmp_path, scenario, HORIZONS[scenario], seed=5))
    _, local = run_episode(s, make_planner(planner), record=False)
    with RemotePlanner.connect(svc.url, planner) as remote:
        _, over_http = run_episode(s, remote, record=False)
        assert remote.requests == local["slots"]
    assert metrics_json(over_http) == metrics_json(local)


def test_dqn_batch_answers_as_in_process_and_as_singles(svc):
    from service.testing import sample_observations

    # 8: the service's batch limit for dqn, whose shipped model runs lookahead per observation
    observations = sample_observations(count=8, horizon_s=20000)
    local = make_planner("dqn")
    local.reset(seed=9)
    want = [d.move.value for d in local.decide_batch(observations)]
    body = {"planner": "dqn", "seed": 9, "observations": [o.model_dump(mode="json") for o in observations]}
    got = httpx.post(svc.url + "/v1/next-moves", json=body, timeout=30).json()["decisions"]
    assert [d["move"] for d in got] == want
    singles = [httpx.post(svc.url + "/v1/next-move", json={"planner": "dqn", "seed": 9, "observation": b},
                          timeout=30).json()["move"] for b in body["observations"]]
    assert singles == want


def test_remote_batch_is_split_within_both_request_limits():
    from service.testing import sample_observations

    observations = sample_observations(count=20, horizon_s=20000)
    remote = RemotePlanner("http://127.0.0.1:9", "dqn")  # no request is sent
    try:
        assert [len(p) for p in remote._parts(observations)] == [20] and remote._parts([]) == []
        remote.max_batch = 8
        assert [len(p) for p in remote._parts(observations)] == [8, 8, 4]
        points = [len(o.relays.id) + len(o.safe_spots) for o in observations]
        remote.max_points = 3 * max(points)
        parts = remote._parts(observations)
        assert [o for p in parts for o in p] == list(observations)  # in order, none lost
        assert all(len(p) <= 8 and sum(len(o.relays.id) + len(o.safe_spots) for o in p) <= remote.max_points
                   for p in parts)
        assert len(parts) > 3
    finally:
        remote.close()


def test_remote_batch_answers_as_in_process(svc):
    from service.testing import sample_observations

    observations = sample_observations(count=30, horizon_s=20000)
    with RemotePlanner.connect(svc.url, "tsp") as remote:
        got = remote.decide_batch(observations)
    want = make_planner("tsp").decide_batch(observations)
    assert [d.model_dump() for d in got] == [d.model_dump() for d in want]


def assert_clean_failure(result: subprocess.CompletedProcess, *needles: str) -> None:
    assert result.returncode == 2, (result.returncode, result.stderr)
    assert "Traceback" not in result.stderr and "Traceback" not in result.stdout
    for needle in needles:
        assert needle in result.stderr, result.stderr


def test_cli_unreachable_service_exits_2(tmp_path):
    from service.testing import free_port

    path = short_scenario(tmp_path, "static", 600, seed=1)
    r = run_cli(str(path), "-q", "--no-plots", "-o", str(tmp_path / "o"), "--planner-url", f"http://127.0.0.1:{free_port()}")
    assert_clean_failure(r, "cannot reach the planner service")
    assert not (tmp_path / "o" / "metrics.json").exists()


def test_cli_unknown_remote_planner_and_bad_url_exit_2(svc, tmp_path):
    path = short_scenario(tmp_path, "static", 600, seed=1)
    r = run_cli(str(path), "-p", "nope", "-q", "--no-plots", "-o", str(tmp_path / "o"), "--planner-url", svc.url)
    assert_clean_failure(r, "no planner 'nope'", "greedy")
    r = run_cli(str(path), "-q", "--no-plots", "-o", str(tmp_path / "o"), "--planner-url", "localhost:1")
    assert_clean_failure(r, "not an http")


def test_cli_service_answering_an_error_mid_run_exits_2(tmp_path):
    path = short_scenario(tmp_path, "static", 600, seed=1)
    env = {"COLLECTOR_SIM_MAX_BODY_BYTES": "300", "COLLECTOR_SIM_PLANNERS": '["greedy"]'}
    with ServiceProcess(env=env) as tiny:  # every observation is too big
        r = run_cli(str(path), "-q", "--no-plots", "-o", str(tmp_path / "o"), "-p", "greedy", "--planner-url", tiny.url)
    assert_clean_failure(r, "answered 413")
    assert not (tmp_path / "o" / "metrics.json").exists()


@pytest.fixture(scope="module")
def dqn_svc(tmp_path_factory):
    """The service with the real dqn planner, on an untrained model of the default network (the
    decisions are arbitrary but deterministic, which is all parity needs)."""
    from planners.registry import planner_names

    assert "dqn" in planner_names(), "the dqn planner is not registered"
    from service.testing import untrained_dqn_model

    model = untrained_dqn_model(tmp_path_factory.mktemp("dqn"))  # a changed model format fails here
    # A limit by name (the untrained network alone is not costly): the client must split batches.
    env = {"COLLECTOR_SIM_PLANNERS": '["dqn"]', "COLLECTOR_SIM_DQN_MODEL_PATH": str(model),
           "COLLECTOR_SIM_PLANNER_MAX_BATCH": '{"dqn": 8}'}
    with ServiceProcess(env=env) as s:
        s.model = model
        yield s


def test_dqn_over_http_matches_in_process_and_batches_answer_as_singles(dqn_svc, tmp_path):
    import httpx

    from service.testing import sample_observations

    local = make_planner("dqn", model=dqn_svc.model)
    info = {p["name"]: p for p in httpx.get(dqn_svc.url + "/v1/planners").json()["planners"]}["dqn"]
    assert info["available"] and info["learned"] and info["model_version"] == local.model_version
    s = load_scenario(short_scenario(tmp_path, "diurnal", 6000, seed=2))
    _, in_process = run_episode(s, local, record=False)
    with RemotePlanner.connect(dqn_svc.url, "dqn") as remote:
        _, over_http = run_episode(s, remote, record=False)
        observations = sample_observations(count=20, horizon_s=20000)
        assert remote.max_batch == 8  # the service's limit for dqn: the client sends three requests
        before = remote.requests
        batch = remote.decide_batch(observations)
        assert remote.requests - before == 3
        singles = [remote.decide(o) for o in observations]
    assert metrics_json(over_http) == metrics_json(in_process)
    assert [d.move for d in batch] == [d.move for d in singles] == [d.move for d in local.decide_batch(observations)]
