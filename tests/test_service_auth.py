"""API key on: /v1 and /metrics need it (401 without or wrong), probes and docs do not, and only a
request with the key learns from /readyz why a planner failed. CORS only for the configured
origins."""

from __future__ import annotations

import json

import httpx
import pytest

from service.testing import ServiceProcess, sample_observations

KEY = "s3cret-key"


@pytest.fixture(scope="module")
def svc():
    env = {"COLLECTOR_SIM_PLANNERS": '["greedy"]', "COLLECTOR_SIM_API_KEY": KEY,
           "COLLECTOR_SIM_CORS_ORIGINS": json.dumps(["https://sim.example.org"]), "COLLECTOR_SIM_DOCS": "true",
           "COLLECTOR_SIM_EXTRA_PLANNERS": json.dumps({"gone": "/srv/secret/plugins/gone:Planner"})}
    with ServiceProcess(env=env) as s:
        yield s


@pytest.fixture(scope="module")
def request_body():
    return {"planner": "greedy", "observation": sample_observations(count=1, horizon_s=600)[0].model_dump(mode="json")}


@pytest.mark.parametrize("method,path", [("GET", "/v1/planners"), ("POST", "/v1/next-move"),
                                         ("POST", "/v1/next-moves"), ("GET", "/metrics")])
@pytest.mark.parametrize("headers", [{}, {"X-API-Key": "wrong"}, {"Authorization": "Bearer wrong"},
                                     {"Authorization": KEY}])
def test_without_the_right_key_is_401(svc, request_body, method, path, headers):
    r = httpx.request(method, svc.url + path, json=request_body, headers=headers)
    assert r.status_code == 401
    assert "API key" in r.json()["detail"]


@pytest.mark.parametrize("headers", [{"X-API-Key": KEY}, {"Authorization": f"Bearer {KEY}"}])
def test_with_the_key_it_answers(svc, request_body, headers):
    r = httpx.post(svc.url + "/v1/next-move", json=request_body, headers=headers)
    assert r.status_code == 200 and r.json()["planner"] == "greedy"
    assert httpx.get(svc.url + "/v1/planners", headers=headers).status_code == 200
    assert httpx.get(svc.url + "/metrics", headers=headers).status_code == 200


def test_refused_requests_are_counted(svc):
    def refused(text: str) -> float:
        line = next((ln for ln in text.splitlines() if ln.startswith('collector_sim_rejected_total{status="401"}')), None)
        return float(line.rsplit(" ", 1)[1]) if line else 0.0

    before = refused(httpx.get(svc.url + "/metrics", headers={"X-API-Key": KEY}).text)
    for _ in range(3):
        httpx.get(svc.url + "/v1/planners")
    after = refused(httpx.get(svc.url + "/metrics", headers={"X-API-Key": KEY}).text)
    assert after - before == 3


@pytest.mark.parametrize("path", ["/healthz", "/readyz", "/v2/health/live", "/v2/health/ready", "/openapi.json",
                                  "/docs"])
def test_probes_and_docs_need_no_key(svc, path):
    assert httpx.get(svc.url + path).status_code == 200


def test_readyz_tells_why_a_planner_failed_only_to_a_key_holder(svc):
    anonymous = httpx.get(svc.url + "/readyz")
    assert anonymous.json()["planners"] == {"gone": "unready", "greedy": "ready"}
    assert "/srv/secret" not in anonymous.text
    for headers in ({"X-API-Key": KEY}, {"Authorization": f"Bearer {KEY}"}):
        detailed = httpx.get(svc.url + "/readyz", headers=headers).json()["planners"]
        assert detailed["gone"].startswith("unavailable: ") and detailed["greedy"] == "ready"
    assert httpx.get(svc.url + "/readyz", headers={"X-API-Key": "wrong"}).json()["planners"]["gone"] == "unready"


def test_cors_answers_the_configured_origin_only(svc):
    ok = httpx.options(svc.url + "/v1/next-move", headers={
        "Origin": "https://sim.example.org", "Access-Control-Request-Method": "POST",
        "Access-Control-Request-Headers": "x-api-key,content-type"})
    assert ok.status_code == 200
    assert ok.headers["access-control-allow-origin"] == "https://sim.example.org"
    other = httpx.options(svc.url + "/v1/next-move", headers={
        "Origin": "https://evil.example.com", "Access-Control-Request-Method": "POST"})
    assert other.headers.get("access-control-allow-origin") != "https://evil.example.com"
    for path, method, headers in (("/v1/sessions/abc/next-move", "POST", "x-session-secret,content-type"),
                                  ("/v1/sessions/abc", "DELETE", "x-session-secret")):  # sessions from a browser
        pre = httpx.options(svc.url + path, headers={"Origin": "https://sim.example.org",
                                                     "Access-Control-Request-Method": method,
                                                     "Access-Control-Request-Headers": headers})
        assert pre.status_code == 200, (path, pre.text)


def test_remote_planner_sends_the_key_from_the_environment(svc, request_body, monkeypatch):
    from simulator.observation import Observation
    from simulator.app.remote import RemotePlanner, RemotePlannerError

    obs = Observation.model_validate(request_body["observation"])
    monkeypatch.delenv("COLLECTOR_SIM_API_KEY", raising=False)
    with pytest.raises(RemotePlannerError, match="401"):
        RemotePlanner.connect(svc.url, "greedy")
    monkeypatch.setenv("COLLECTOR_SIM_API_KEY", KEY)
    with RemotePlanner.connect(svc.url, "greedy") as remote:
        assert remote.act(obs).value in obs.allowed_moves


def test_only_the_configured_planners_are_served(svc):
    listed = httpx.get(svc.url + "/v1/planners", headers={"X-API-Key": KEY}).json()["planners"]
    assert [p["name"] for p in listed] == ["gone", "greedy"]
