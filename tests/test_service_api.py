"""The planner service, really started under uvicorn on loopback and spoken to over HTTP: every
endpoint and every error class, plus planners that fail to load, fail to decide or misbehave."""

from __future__ import annotations

import json
import textwrap
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest

from planners.registry import make_planner, planner_names
from service.testing import ServiceProcess, sample_observations

TEST_PLANNERS = textwrap.dedent('''
    import json
    from pathlib import Path

    from planners.base import Planner
    from simulator.observation import Decision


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


    class CheckpointPlanner(Planner):
        name = "ckpt"
        description = "reads a JSON checkpoint from the configured path"
        learned = True
        moves = ("north", "east", "south", "west")

        def __init__(self, model_path=None):
            self.model_version = json.loads(Path(model_path).read_text())["version"]

        def decide(self, obs):
            return Decision(move=obs.allowed_moves[0])
''')

EXTRA = {
    "broken": "svc_test_planners:BrokenPlanner",
    "faulty": "svc_test_planners:FaultyPlanner",
    "rogue": "svc_test_planners:RoguePlanner",
    "ckpt_ok": "svc_test_planners:CheckpointPlanner",
    "ckpt_corrupt": "svc_test_planners:CheckpointPlanner",
    "ckpt_missing": "svc_test_planners:CheckpointPlanner",
}


@pytest.fixture(scope="module")
def svc(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("service")
    (tmp / "svc_test_planners.py").write_text(TEST_PLANNERS)
    (tmp / "good.json").write_text(json.dumps({"version": "ckpt-7"}))
    (tmp / "corrupt.json").write_bytes(b"\x00\x01not json")
    env = {
        "COLLECTOR_SIM_EXTRA_PLANNERS": json.dumps(EXTRA),
        "COLLECTOR_SIM_PLANNER_MODELS": json.dumps({
            "ckpt_ok": str(tmp / "good.json"),
            "ckpt_corrupt": str(tmp / "corrupt.json"),
            "ckpt_missing": str(tmp / "missing.json"),
        }),
        "COLLECTOR_SIM_MAX_BODY_BYTES": "200000",
        "COLLECTOR_SIM_MAX_BATCH": "50",
    }
    if "dqn" in planner_names():  # the DQN's own checkpoint path, pointed at a corrupt file
        env["COLLECTOR_SIM_DQN_MODEL_PATH"] = str(tmp / "corrupt.json")
    with ServiceProcess(env=env, extra_pythonpath=[tmp]) as s:
        yield s


@pytest.fixture(scope="module")
def client(svc):
    with httpx.Client(base_url=svc.url, timeout=30) as c:
        yield c


@pytest.fixture(scope="module")
def observations():
    return sample_observations(count=40, horizon_s=30000)


def body(planner: str, obs, **extra) -> dict:
    return {"planner": planner, "observation": obs.model_dump(mode="json"), **extra}


def one_obs_batch(planner: str, obs) -> dict:
    return {"planner": planner, "observations": [obs.model_dump(mode="json")]}


def issue_locs(response) -> list[list]:
    assert response.status_code == 422, response.text
    return [issue["loc"] for issue in response.json()["detail"]]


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
    assert ready["planners"]["broken"].startswith("unavailable: OSError")
    assert "dqn_model_version" in ready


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


# --- decisions -----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["greedy", "tsp", "random"])
def test_next_move_matches_the_in_process_planner(client, observations, name):
    local = make_planner(name)
    for obs in observations[::4]:
        r = client.post("/v1/next-move", json=body(name, obs))
        assert r.status_code == 200, r.text
        got = r.json()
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


@pytest.mark.parametrize("planner,seed", [("tsp", None), ("random", 5), ("dqn-target", 3)])
def test_batch_answers_as_the_single_requests_do(client, observations, planner, seed):
    """Also for episodic planners whose batches are fresh (random, dqn-target): one forward pass,
    each observation answered as a freshly reset planner with the request's seed would."""
    batch = [o.model_dump(mode="json") for o in observations[:20]]
    r = client.post("/v1/next-moves", json={"planner": planner, "observations": batch, "seed": seed})
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["planner"] == planner and len(out["decisions"]) == 20
    singles = [client.post("/v1/next-move", json=body(planner, o, seed=seed)).json() for o in observations[:20]]
    assert [d["move"] for d in out["decisions"]] == [s["move"] for s in singles]
    assert [d["target"] for d in out["decisions"]] == [s["target"] for s in singles]


def test_learned_planner_reports_its_model_version(client, observations):
    r = client.post("/v1/next-move", json=body("ckpt_ok", observations[0]))
    assert r.status_code == 200 and r.json()["model_version"] == "ckpt-7"


# --- errors --------------------------------------------------------------------------------------


def test_unknown_planner_is_404(client, observations):
    r = client.post("/v1/next-move", json=body("nope", observations[0]))
    assert r.status_code == 404
    assert "nope" in r.json()["detail"] and "greedy" in r.json()["detail"]
    r = client.post("/v1/next-moves", json=one_obs_batch("nope", observations[0]))
    assert r.status_code == 404


@pytest.mark.parametrize("name", ["broken", "ckpt_corrupt", "ckpt_missing"])
def test_planner_that_failed_to_load_is_503_and_the_others_keep_working(client, observations, name):
    r = client.post("/v1/next-move", json=body(name, observations[0]))
    assert r.status_code == 503
    assert name in r.json()["detail"]
    assert client.post("/v1/next-moves", json=one_obs_batch(name, observations[0])).status_code == 503
    assert client.post("/v1/next-move", json=body("greedy", observations[0])).status_code == 200


def test_dqn_with_a_corrupt_checkpoint_is_503_for_dqn_only(client, observations):
    if "dqn" not in planner_names():
        pytest.skip("the dqn planner is not registered yet")
    r = client.post("/v1/next-move", json=body("dqn", observations[0]))
    assert r.status_code == 503 and "dqn" in r.json()["detail"]
    assert client.post("/v1/next-move", json=body("tsp", observations[0])).status_code == 200


def test_planner_raising_is_a_4xx_with_its_message(client, observations):
    r = client.post("/v1/next-move", json=body("faulty", observations[0]))
    assert r.status_code == 422
    assert "faulty" in r.json()["detail"] and "boom" in r.json()["detail"]
    r = client.post("/v1/next-moves", json=one_obs_batch("faulty", observations[0]))
    assert r.status_code == 422


def test_planner_answering_a_move_the_observation_forbids_is_422(client, observations):
    obs = observations[0].model_dump(mode="json")
    obs["allowed_moves"] = ["north", "east", "south", "west"]
    r = client.post("/v1/next-move", json={"planner": "rogue", "observation": obs})
    assert r.status_code == 422 and "allowed_moves" in r.json()["detail"]


def mutated(obs, path: list, value):
    d = obs.model_dump(mode="json")
    target = d
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    return {"planner": "greedy", "observation": d}


@pytest.mark.parametrize(
    "path,value,loc",
    [
        (["position"], [99, 0], ["body", "observation", "position"]),
        (["position"], [-1, 0], ["body", "observation", "position", 0]),
        (["energy_j"], -5.0, ["body", "observation", "energy_j"]),
        (["energy_j"], 1e12, ["body", "observation", "energy_j"]),
        (["relays", "x"], [1, 2], ["body", "observation", "relays", "x"]),
        (["relays", "buffered_bits"], [1.0], ["body", "observation", "relays", "buffered_bits"]),
        (["allowed_moves"], ["north", "up"], ["body", "observation", "allowed_moves", 1]),
        (["allowed_moves"], ["north", "north"], ["body", "observation", "allowed_moves"]),
        (["safe_spots"], [[0, 0], [50, 50]], ["body", "observation", "safe_spots", 1]),
        (["grid_size"], "20", ["body", "observation", "grid_size"]),
        (["teleport"], True, ["body", "observation", "teleport"]),
        (["range_cells"], 500.0, ["body", "observation", "range_cells"]),  # over the service's limit
    ],
)
def test_malformed_or_inconsistent_observation_is_422_naming_the_field(client, observations, path, value, loc):
    r = client.post("/v1/next-move", json=mutated(observations[0], path, value))
    assert loc in issue_locs(r)


def test_missing_observation_field_is_422_naming_it(client, observations):
    d = observations[0].model_dump(mode="json")
    del d["link_rate_bps"]
    r = client.post("/v1/next-move", json={"planner": "greedy", "observation": d})
    assert ["body", "observation", "link_rate_bps"] in issue_locs(r)


@pytest.mark.parametrize(
    "raw",
    [b"", b"{", b"not json", b"[]", b"null", b'{"planner": 3}', b"\xff\xfe\x00", b'{"planner":"greedy"}',
     b"[" * 5000 + b"]" * 5000, b'{"planner":"greedy","observation":{"grid_size":1e400}}'],
)
def test_odd_json_is_422_never_500(client, raw):
    for path in ("/v1/next-move", "/v1/next-moves"):
        r = client.post(path, content=raw, headers={"content-type": "application/json"})
        assert r.status_code == 422, (raw[:40], r.status_code, r.text[:200])
        assert isinstance(r.json()["detail"], list)


def test_oversized_body_is_413(client, observations):
    big = [observations[0].model_dump(mode="json")] * 400  # > 200 kB, the limit of this server
    r = client.post("/v1/next-moves", json={"planner": "greedy", "observations": big})
    assert r.status_code == 413 and "200000" in r.json()["detail"]

    def chunks():  # no Content-Length: counted while reading
        payload = json.dumps({"planner": "greedy", "observations": big}).encode()
        for i in range(0, len(payload), 65536):
            yield payload[i:i + 65536]

    r = client.post("/v1/next-moves", content=chunks(), headers={"content-type": "application/json"})
    assert r.status_code == 413


def test_batch_larger_than_the_limit_is_422(client, observations):
    small = observations[0].model_dump(mode="json")
    small["relays"] = {k: v[:1] for k, v in small["relays"].items()}
    r = client.post("/v1/next-moves", json={"planner": "greedy", "observations": [small] * 51})
    assert ["body", "observations"] in issue_locs(r)
    assert client.post("/v1/next-moves", json={"planner": "greedy", "observations": [small] * 50}).status_code == 200


def test_empty_batch_is_422(client):
    r = client.post("/v1/next-moves", json={"planner": "greedy", "observations": []})
    assert ["body", "observations"] in issue_locs(r)


def test_unknown_path_and_wrong_method(client):
    assert client.get("/v1/nothing").status_code == 404
    assert client.get("/v1/next-move").status_code == 405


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


def test_openapi_and_docs(client):
    r = client.get("/openapi.json")
    assert r.status_code == 200
    spec = r.json()
    assert {"/healthz", "/readyz", "/v1/planners", "/v1/next-move", "/v1/next-moves", "/metrics"} <= set(spec["paths"])
    req = spec["paths"]["/v1/next-move"]["post"]["requestBody"]["content"]["application/json"]["schema"]
    assert req == {"$ref": "#/components/schemas/NextMoveRequest"}
    components = spec["components"]["schemas"]
    assert components["NextMoveRequest"]["properties"]["observation"] == {"$ref": "#/components/schemas/Observation"}
    assert "relays" in components["Observation"]["properties"] and "RelayTable" in components
    assert client.get("/docs").status_code == 200


def test_cors_is_off_by_default(client):
    r = client.options("/v1/planners", headers={"Origin": "https://example.org", "Access-Control-Request-Method": "GET"})
    assert "access-control-allow-origin" not in r.headers
    r = client.get("/healthz", headers={"Origin": "https://example.org"})
    assert "access-control-allow-origin" not in r.headers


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
