"""The planner service, really started under uvicorn on loopback and spoken to over HTTP: health,
readiness, the planner list, decisions as in-process, metrics and many clients at once. Errors are
in test_service_errors.py, hostile requests in test_service_limits.py."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest

from planners.registry import make_planner, planner_names
from tests.service_support import EXTRA, LIMITS, body, one_obs_batch, shared_observations, shared_svc  # noqa: F401


@pytest.fixture(scope="module")
def svc(shared_svc):
    return shared_svc


@pytest.fixture(scope="module")
def client(svc):
    with httpx.Client(base_url=svc.url, timeout=30) as c:
        yield c


@pytest.fixture(scope="module")
def observations(shared_observations):
    return shared_observations


# --- health, readiness, planners -----------------------------------------------------------------


def test_healthz(client):
    r = client.get("/healthz")
    assert r.status_code == 200 and r.json() == {"status": "ok"}


def test_readyz_is_degraded_and_names_what_failed(client):
    r = client.get("/readyz")
    assert r.status_code == 200
    ready = r.json()
    assert ready["status"] == "degraded"
    assert ready["planners"]["greedy"] == "ready" and ready["planners"]["ckpt_ok"] == "ready"
    # why it failed (the error may name a path) is for /v1/planners and key holders, not for probes
    assert ready["planners"]["broken"] == "unready" and "OSError" not in r.text and "nowhere" not in r.text
    assert "dqn_model_version" in ready
    assert client.get("/v2/health/ready").json() == ready  # the KServe v2 name
    assert client.get("/v2/health/live").json() == {"status": "ok"}
    assert client.head("/healthz").status_code == 200 and client.head("/readyz").status_code == 200


def test_planners_lists_every_registered_and_extra_planner(client):
    r = client.get("/v1/planners")
    assert r.status_code == 200
    by_name = {p["name"]: p for p in r.json()["planners"]}
    assert set(planner_names()) | set(EXTRA) == set(by_name)
    greedy = by_name["greedy"]
    assert greedy["available"] and not greedy["learned"] and greedy["model_version"] is None
    assert greedy["allowed_moves"] == ["north", "east", "south", "west", "hover"]
    assert greedy["description"]
    ckpt = by_name["ckpt_ok"]
    assert ckpt["learned"] and ckpt["model_version"] == "ckpt-7"
    assert ckpt["allowed_moves"] == ["north", "east", "south", "west"]
    assert not by_name["broken"]["available"] and "no such file" in by_name["broken"]["error"]
    assert not by_name["ckpt_corrupt"]["available"]
    assert "FileNotFoundError" in by_name["ckpt_missing"]["error"]
    assert by_name["random"]["episodic"] and not by_name["greedy"]["episodic"]
    # the batch limits the client chunks by: the global one (50 here, LIMITS), or a costly planner's (8):
    # lookahead, and dqn-target, whose shipped model reads lookahead's choice
    assert greedy["max_batch"] == int(LIMITS["COLLECTOR_SIM_MAX_BATCH"]) == 50
    assert by_name["lookahead"]["max_batch"] == by_name["dqn-target"]["max_batch"] == 8
    assert by_name["lookahead-macro"]["max_batch"] == 8 and not by_name["lookahead-macro"]["learned"]
    assert greedy["max_points"] == 2048 and by_name["dqn-target"]["max_points"] == 512


# --- decisions -----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["greedy", "tsp", "random", "lookahead-macro"])
def test_next_move_matches_the_in_process_planner(client, observations, name):
    local = make_planner(name)
    for obs in observations[::4]:
        r = client.post("/v1/next-move", json=body(name, obs))
        assert r.status_code == 200, r.text
        got = r.json()
        local.reset()  # a stateless request is a fresh episode (lookahead-macro: no macro carried over)
        want = local.decide(obs)
        assert got["move"] == want.move.value
        assert got["target"] == want.target and got["target_kind"] == want.target_kind
        assert got["planner"] == name and got["model_version"] is None


def test_greedy_reports_the_target_it_heads_for(client, observations):
    targets = [client.post("/v1/next-move", json=body("greedy", o)).json() for o in observations]
    relays = {(x, y) for o in observations for x, y in zip(o.relays.x, o.relays.y)}
    heading = [t for t in targets if t["target_kind"] == "relay"]
    assert heading, "greedy never headed for a relay"
    assert all(tuple(t["target"]) in relays for t in heading)


def test_seed_reaches_seeded_planners(client, observations):
    obs = observations[5]
    for seed in (1, 2, 3, 11):
        local = make_planner("random")
        local.reset(seed=seed)
        r = client.post("/v1/next-move", json=body("random", obs, seed=seed))
        assert r.json()["move"] == local.decide(obs).move.value


@pytest.mark.parametrize("planner,seed", [("tsp", None), ("random", 5), ("dqn-target", 3), ("lookahead-macro", None)])
def test_batch_answers_as_the_single_requests_do(client, observations, planner, seed):
    """Also for episodic planners whose batches are fresh (random, dqn-target): one forward pass,
    each observation answered as a freshly reset planner with the request's seed would."""
    n = 8  # dqn-target's batch limit (its model reads lookahead's plan scores, service/settings.py)
    batch = [o.model_dump(mode="json") for o in observations[:n]]
    r = client.post("/v1/next-moves", json={"planner": planner, "observations": batch, "seed": seed})
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["planner"] == planner and len(out["decisions"]) == n
    singles = [client.post("/v1/next-move", json=body(planner, o, seed=seed)).json() for o in observations[:n]]
    assert [d["move"] for d in out["decisions"]] == [s["move"] for s in singles]
    assert [d["target"] for d in out["decisions"]] == [s["target"] for s in singles]


def test_learned_planner_reports_its_model_version(client, observations):
    r = client.post("/v1/next-move", json=body("ckpt_ok", observations[0]))
    assert r.status_code == 200 and r.json()["model_version"] == "ckpt-7"


# --- metrics, docs ---------------------------------------------------------------------------------


def test_metrics_count_requests_and_latency_per_planner(client, observations):
    before = client.get("/metrics").text
    for _ in range(3):
        client.post("/v1/next-move", json=body("tsp", observations[1]))
    client.post("/v1/next-move", json=body("broken", observations[1]))
    text = client.get("/metrics").text

    def value(text: str, line_start: str) -> float:
        for line in text.splitlines():
            if line.startswith(line_start):
                return float(line.rsplit(" ", 1)[1])
        return 0.0

    ok = 'collector_sim_requests_total{endpoint="next-move",planner="tsp",status="200"}'
    assert value(text, ok) - value(before, ok) == 3
    assert value(text, 'collector_sim_requests_total{endpoint="next-move",planner="broken",status="503"}') >= 1
    count = 'collector_sim_decision_seconds_count{endpoint="next-move",planner="tsp"}'
    assert value(text, count) - value(before, count) == 3
    assert 'collector_sim_decision_seconds_bucket{endpoint="next-move",le="0.01",planner="tsp"}' in text
    assert value(text, 'collector_sim_observations_total{planner="tsp"}') >= 3
    assert value(text, "process_resident_memory_bytes") > 10e6 and value(text, "process_open_fds") >= 3
    assert value(text, "collector_sim_requests_in_flight") >= 1  # this request
    assert "collector_sim_open_sessions" in text and "collector_sim_layout_cache_bytes" in text
    assert "collector_sim_encoder_cache_bytes" in text


# --- concurrency -----------------------------------------------------------------------------------


def test_many_simultaneous_clients_get_the_right_answers(svc, observations):
    local = {name: make_planner(name) for name in ("greedy", "tsp")}
    expected = {(name, i): local[name].decide(o).move.value for name in local for i, o in enumerate(observations)}
    bodies = {(name, i): body(name, observations[i]) for name, i in expected}

    def one_client(k: int) -> list[tuple]:
        wrong = []
        with httpx.Client(base_url=svc.url, timeout=30) as c:
            for j in range(12):
                key = ("greedy" if (k + j) % 2 else "tsp", (k * 7 + j) % len(observations))
                r = c.post("/v1/next-move", json=bodies[key])
                if r.status_code != 200 or r.json()["move"] != expected[key]:
                    wrong.append((key, r.status_code, r.text[:100]))
        return wrong

    with ThreadPoolExecutor(max_workers=48) as pool:
        results = list(pool.map(one_client, range(48)))
    assert [w for ws in results for w in ws] == []
    assert httpx.get(svc.url + "/healthz").status_code == 200
