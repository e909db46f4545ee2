"""Every error class of the planner service, over HTTP against the real service: unknown, broken,
faulty and misbehaving planners, malformed and inconsistent observations, bodies that are too big,
not JSON or not finite, wrong methods; the OpenAPI document and the docs."""

from __future__ import annotations

import json

import httpx
import pytest

from planners.registry import planner_names
from tests.service_support import body, issue_locs, one_obs_batch, shared_observations, shared_svc  # noqa: F401


@pytest.fixture(scope="module")
def client(shared_svc):
    with httpx.Client(base_url=shared_svc.url, timeout=30) as c:
        yield c


@pytest.fixture(scope="module")
def observations(shared_observations):
    return shared_observations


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
    assert "dqn" in planner_names(), "the dqn planner is not registered"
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


def test_an_answer_json_cannot_carry_and_a_planner_calling_exit_are_422_and_sessions_stay_put(client, observations):
    """Found by a review: NumPy ints as target gave 503 (the encoding failed after the answer) and
    a session stored that answer, so every retry of the step was 503; sys.exit() gave a bare 500."""
    for name, needle in (("numpy_target", "not two non-negative integers"), ("exiting", "SystemExit")):
        r = client.post("/v1/next-move", json=body(name, observations[0]))
        assert r.status_code == 422 and needle in r.json()["detail"], r.text
        assert client.post("/v1/next-moves", json=one_obs_batch(name, observations[0])).status_code == 422
    opened = client.post("/v1/sessions", json={"planner": "numpy_target"})
    assert opened.status_code == 201, opened.text
    sid, secret = opened.json()["session"], opened.json()["secret"]
    for _ in range(2):  # the retry of the step is decided again, not the stored failure
        r = client.post(f"/v1/sessions/{sid}/next-move", headers={"x-session-secret": secret},
                        json={"step": 0, "observation": observations[0].model_dump(mode="json")})
        assert r.status_code == 422 and "not two non-negative integers" in r.json()["detail"], r.text
    assert client.post("/v1/next-move", json=body("greedy", observations[0])).status_code == 200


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


def test_a_relay_off_the_grid_is_named_by_its_column(client, observations):
    """Found by a review: the loc was ["relays", 0], no path in the column-wise body."""
    d = observations[0].model_dump(mode="json")
    d["relays"]["y"][0] = 99
    r = client.post("/v1/next-move", json={"planner": "greedy", "observation": d})
    assert ["body", "observation", "relays", "y", 0] in issue_locs(r), r.text
    d = observations[0].model_dump(mode="json")
    d["range_cells"] = 20.0000001
    r = client.post("/v1/next-move", json={"planner": "greedy", "observation": d})
    assert "range_cells 20.0000001 is over" in r.json()["detail"][0]["msg"], r.text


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
    big = [observations[0].model_dump(mode="json")] * 600  # > 300 kB, the limit of this server
    r = client.post("/v1/next-moves", json={"planner": "greedy", "observations": big})
    assert r.status_code == 413 and "300000" in r.json()["detail"]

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
    r = client.get("/v1/next-move")
    assert r.status_code == 405 and r.headers["allow"] == "POST"
    r = client.post("/healthz", json={})
    assert r.status_code == 405 and set(r.headers["allow"].split(", ")) == {"GET", "HEAD"}
    r = client.head("/healthz")
    assert r.status_code == 200 and r.content == b""


@pytest.mark.parametrize("content_type", [None, "text/plain", "application/x-www-form-urlencoded",
                                          "multipart/form-data; boundary=x", "application/jsonx"])
def test_only_json_bodies_are_accepted(client, observations, content_type):
    """A browser may post text/plain or a form cross-site without a CORS preflight: 415."""
    raw = json.dumps(body("greedy", observations[0])).encode()
    headers = {} if content_type is None else {"content-type": content_type}
    for path in ("/v1/next-move", "/v1/sessions", "/v1/sessions/x/next-move"):
        r = client.post(path, content=raw, headers=headers)
        assert r.status_code == 415 and "application/json" in r.json()["detail"], (path, r.text)
    r = client.post("/v1/next-move", content=raw, headers={"content-type": "application/json; charset=utf-8"})
    assert r.status_code == 200


@pytest.mark.parametrize("field,literal", [("time_s", "Infinity"), ("energy_j", "NaN"), ("slot_s", "1e400"),
                                           ("battery_j", "Infinity"), ("horizon_s", "-Infinity")])
@pytest.mark.parametrize("planner", ["greedy", "random"])
def test_non_finite_numbers_are_422_with_a_clean_message(client, observations, field, literal, planner):
    d = observations[0].model_dump(mode="json")
    d[field] = 12345.678
    raw = json.dumps({"planner": planner, "observation": d}).replace("12345.678", literal)
    for path, text in (("/v1/next-move", raw),
                       ("/v1/next-moves", raw.replace('"observation": {', '"observations": [{')[:-1] + "]}")):
        r = client.post(path, content=text, headers={"content-type": "application/json"})
        assert r.status_code == 422, (path, r.text)
        issue = r.json()["detail"][0]
        assert field in issue["loc"], issue
        assert "Error" not in issue["msg"] and "Traceback" not in issue["msg"], issue


def test_non_finite_relay_values_name_the_relay(client, observations):
    d = observations[0].model_dump(mode="json")
    d["relays"]["buffered_bits"][1] = 777.25
    raw = json.dumps({"planner": "greedy", "observation": d}).replace("777.25", "Infinity")
    r = client.post("/v1/next-move", content=raw, headers={"content-type": "application/json"})
    assert ["body", "observation", "relays", "buffered_bits", 1] in issue_locs(r)


def test_integral_floats_are_accepted_for_integer_fields(client, observations):
    """JSON Schema counts 537.0 as an integer; a strict parser must not refuse it."""
    d = observations[3].model_dump(mode="json")
    want = client.post("/v1/next-move", json={"planner": "greedy", "observation": d}).json()
    d["grid_size"] = float(d["grid_size"])
    d["position"] = [float(v) for v in d["position"]]
    d["relays"]["x"] = [float(v) for v in d["relays"]["x"]]
    r = client.post("/v1/next-move", json={"planner": "greedy", "observation": d, "seed": 537.0})
    assert r.status_code == 200 and r.json() == want
    d["grid_size"] = 20.5
    assert ["body", "observation", "grid_size"] in issue_locs(client.post("/v1/next-move", json={
        "planner": "greedy", "observation": d}))
    r = client.post("/v1/sessions", json={"planner": "greedy", "seed": 3.0})
    assert r.status_code == 201 and r.json()["seed"] == 3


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
    # this service's limits are in the schema (defaults, and the test server's batch of 50)
    props = components["Observation"]["properties"]
    assert props["grid_size"]["maximum"] == 1024 and props["range_cells"]["maximum"] == 20
    assert props["safe_spots"]["maxItems"] == 64
    assert components["RelayTable"]["properties"]["x"]["maxItems"] == 256
    assert components["NextMovesRequest"]["properties"]["observations"]["maxItems"] == 50
    assert "cells in range" in components["Observation"]["description"]
    assert "head" not in spec["paths"]["/healthz"]
    # Swagger UI would load from a CDN: off unless COLLECTOR_SIM_DOCS is set
    assert client.get("/docs").status_code == 404 and client.get("/redoc").status_code == 404


def test_cors_is_off_by_default(client):
    r = client.options("/v1/planners", headers={"Origin": "https://example.org", "Access-Control-Request-Method": "GET"})
    assert "access-control-allow-origin" not in r.headers
    r = client.get("/healthz", headers={"Origin": "https://example.org"})
    assert "access-control-allow-origin" not in r.headers


