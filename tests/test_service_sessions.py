"""Sessions: episodes of planners that keep memory between moves. Step numbering and retries,
limits and expiry, independence of sessions, and remote-vs-in-process parity for a stateful planner."""

from __future__ import annotations

import json

import httpx
import pytest

from planners.registry import planner_names
from service.planner_pool import PlannerPool
from service.sessions import SessionLimit, SessionNotFound, SessionStore, StepConflict, WrongSecret
from service.testing import ROOT, ServiceProcess, sample_observations
from tests.service_support import write_test_planners
from simulator.episode import run_episode
from simulator.observation import Observation
from simulator.outputs import metrics_json
from simulator.app.remote import RemotePlanner
from simulator.scenario import load_scenario

@pytest.fixture(scope="module")
def svc(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sessions")
    write_test_planners(tmp)
    served = ["greedy", "lookahead-macro"] + (["dqn-target"] if "dqn-target" in planner_names() else [])
    env = {"COLLECTOR_SIM_PLANNERS": json.dumps(served),
           "COLLECTOR_SIM_EXTRA_PLANNERS": json.dumps({"lap": "svc_test_planners:LapPlanner"}),
           "COLLECTOR_SIM_MAX_SESSIONS": "6", "COLLECTOR_SIM_MAX_SESSIONS_PER_CLIENT": "4"}
    with ServiceProcess(env=env, extra_pythonpath=[tmp]) as s:
        s.tmp = tmp
        yield s


@pytest.fixture(scope="module")
def observations():
    return [o.model_dump(mode="json") for o in sample_observations(count=30, horizon_s=20000)]


SECRETS: dict[str, str] = {}  # session id -> its owner secret, as a client keeps it


def open_session(url: str, planner: str = "lap", seed: int | None = None) -> str:
    r = httpx.post(url + "/v1/sessions", json={"planner": planner, "seed": seed})
    assert r.status_code == 201, r.text
    SECRETS[r.json()["session"]] = r.json()["secret"]
    return r.json()["session"]


def owner(sid: str) -> dict:
    return {"x-session-secret": SECRETS.get(sid, "")}


def step(url: str, sid: str, k: int, obs: dict, headers: dict | None = None) -> httpx.Response:
    return httpx.post(f"{url}/v1/sessions/{sid}/next-move", json={"step": k, "observation": obs},
                      headers=owner(sid) if headers is None else headers)


def close(url: str, sid: str, headers: dict | None = None) -> httpx.Response:
    return httpx.delete(f"{url}/v1/sessions/{sid}", headers=owner(sid) if headers is None else headers)


def test_session_steps_repeat_and_conflict(svc, observations):
    sid = open_session(svc.url)
    try:
        answers = []
        for k in range(8):
            r = step(svc.url, sid, k, observations[k])
            assert r.status_code == 200, r.text
            assert r.json()["step"] == k and r.json()["session"] == sid
            answers.append(r.json()["move"])
        # a retried step gets the same answer, though the planner would now answer differently
        again = step(svc.url, sid, 7, observations[0])
        assert again.status_code == 200 and again.json()["move"] == answers[7]
        assert answers[6] in ("east", "north", "south", "west")  # the 7th move came from the cycle
        for wrong in (5, 9):
            r = step(svc.url, sid, wrong, observations[0])
            assert r.status_code == 409 and "send step 8" in r.json()["detail"]
        assert step(svc.url, sid, 8, observations[8]).status_code == 200
    finally:
        assert close(svc.url, sid).status_code == 204
    assert step(svc.url, sid, 9, observations[9]).status_code == 404
    assert close(svc.url, sid).status_code == 404


def test_sessions_are_independent(svc, observations):
    a, b = open_session(svc.url), open_session(svc.url)
    try:
        moves_a = [step(svc.url, a, k, observations[k]).json()["move"] for k in range(7)]
        moves_b = [step(svc.url, b, k, observations[k]).json()["move"] for k in range(7)]
        assert moves_a == moves_b  # b's counter did not see a's moves
    finally:
        close(svc.url, a)
        close(svc.url, b)


def test_stateless_requests_of_a_planner_with_memory_share_nothing(svc, observations):
    from planners.greedy import GreedyPlanner

    # an observation where greedy does not answer "east", the 7th move of a shared counter
    obs = next(o for o in observations if GreedyPlanner().decide(Observation.model_validate(o)).move.value != "east")
    singles = {httpx.post(svc.url + "/v1/next-move", json={"planner": "lap", "observation": obs}).json()["move"]
               for _ in range(9)}
    batch = httpx.post(svc.url + "/v1/next-moves", json={"planner": "lap", "observations": [obs] * 9}).json()
    sid = open_session(svc.url)
    first = step(svc.url, sid, 0, obs).json()["move"]  # a fresh planner's answer
    close(svc.url, sid)
    assert singles == {first}
    assert {d["move"] for d in batch["decisions"]} == {first}  # no 7th move of a shared counter


def test_session_errors(svc, observations):
    assert httpx.post(svc.url + "/v1/sessions", json={"planner": "nope"}).status_code == 404
    assert httpx.post(svc.url + "/v1/sessions", json={"planner": "lap", "seed": -1}).status_code == 422
    assert step(svc.url, "no-such-session", 0, observations[0]).status_code == 404
    sid = open_session(svc.url)
    try:
        bad = dict(observations[0], position=[99, 99])
        r = step(svc.url, sid, 0, bad)
        assert r.status_code == 422 and ["body", "observation", "position"] in [i["loc"] for i in r.json()["detail"]]
        r = step(svc.url, sid, -1, observations[0])
        assert r.status_code == 422
        assert step(svc.url, sid, 0, observations[0]).status_code == 200  # the failures did not advance it
    finally:
        close(svc.url, sid)


def test_sessions_need_their_secret(svc, observations):
    sid = open_session(svc.url)
    try:
        for headers in ({}, {"x-session-secret": "guess"}, {"x-session-secret": SECRETS[sid][:-1]}):
            r = step(svc.url, sid, 0, observations[0], headers=headers)
            assert r.status_code == 403 and "secret" in r.json()["detail"], r.text
            assert close(svc.url, sid, headers=headers).status_code == 403
        assert step(svc.url, sid, 0, observations[0]).status_code == 200  # the owner's session is intact
        with httpx.Client(base_url=svc.url) as jar:  # a client with a cookie jar needs no header
            r = jar.post("/v1/sessions", json={"planner": "lap"})
            other = r.json()["session"]
            assert jar.post(f"/v1/sessions/{other}/next-move", json={"step": 0, "observation": observations[0]}
                            ).status_code == 200
            assert step(svc.url, other, 1, observations[1], headers={}).status_code == 403  # not without it
            assert jar.delete(f"/v1/sessions/{other}").status_code == 204
    finally:
        assert close(svc.url, sid).status_code == 204


def open_from(url: str, address: str) -> httpx.Response:
    with httpx.Client(transport=httpx.HTTPTransport(local_address=address)) as c:
        return c.post(url + "/v1/sessions", json={"planner": "greedy"})


def test_session_caps_per_client_and_in_all_answer_429_with_retry_after(svc):
    opened = []
    try:
        while True:  # one client: at most 4
            r = open_from(svc.url, "127.0.0.1")
            if r.status_code != 201:
                break
            opened.append(r.json())
            assert len(opened) <= 4
        assert len(opened) == 4
        assert r.status_code == 429 and "this client" in r.json()["detail"]
        assert 1 <= int(r.headers["retry-after"]) <= 600
        # another client is not locked out ...
        for _ in range(2):
            r = open_from(svc.url, "127.0.0.2")
            assert r.status_code == 201, r.text
            opened.append(r.json())
        # ... until the worker's cap (6) is reached
        r = open_from(svc.url, "127.0.0.3")
        assert r.status_code == 429 and "sessions are open" in r.json()["detail"] and int(r.headers["retry-after"]) >= 1
    finally:
        for info in opened:
            httpx.delete(f"{svc.url}/v1/sessions/{info['session']}", headers={"x-session-secret": info["secret"]})
    assert httpx.post(svc.url + "/v1/sessions", json={"planner": "greedy"}).status_code == 201


def test_stateful_planner_over_a_session_matches_in_process(svc, tmp_path):
    import sys

    sys.path.insert(0, str(svc.tmp))
    try:
        from svc_test_planners import LapPlanner
    finally:
        sys.path.remove(str(svc.tmp))
    s = load_scenario(ROOT / "scenarios" / "static.yaml").model_copy(update={"horizon_s": 8000.0})
    _, local = run_episode(s, LapPlanner(), record=False)
    with RemotePlanner.connect(svc.url, "lap") as remote:
        assert remote.use_session
        _, over_http = run_episode(s, remote, record=False)
    assert metrics_json(over_http) == metrics_json(local)
    with RemotePlanner.connect(svc.url, "lap", session=False) as stateless:  # a fresh planner per move
        _, forgetful = run_episode(s, stateless, record=False)
    assert metrics_json(forgetful) != metrics_json(local)


@pytest.mark.parametrize("name", ["dqn-target", "lookahead-macro"])  # both keep their macro between moves
def test_a_macro_planner_over_a_session_matches_in_process(svc, name):
    assert name in planner_names(), f"{name} is not registered"
    pool = PlannerPool().load()
    entry = pool.entries[name]
    assert entry.planner is not None, f"{name} does not load: {entry.error}"
    s = load_scenario(ROOT / "scenarios" / "diurnal.yaml").model_copy(update={"horizon_s": 8000.0})
    _, local = run_episode(s, entry.fresh(s.seed), record=False)
    with RemotePlanner.connect(svc.url, name) as remote:
        _, over_http = run_episode(s, remote, record=False)
    assert metrics_json(over_http) == metrics_json(local)
    with RemotePlanner.connect(svc.url, name, session=False) as stateless:  # a fresh macro every move
        _, forgetful = run_episode(s, stateless, record=False)
    assert metrics_json(forgetful) != metrics_json(local)


# --- the store itself, on a fake clock ----------------------------------------------------------------


class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def test_store_expires_idle_sessions_and_bounds_their_number():
    entry = PlannerPool().load().entries["greedy"]
    clock = Clock()
    store = SessionStore(max_sessions=2, ttl_s=10, clock=clock)
    a = store.open(entry, None)
    clock.now = 6
    b = store.open(entry, None)
    with pytest.raises(SessionLimit) as full:
        store.open(entry, None)
    assert full.value.retry_after_s == 4  # a expires at 10
    clock.now = 12  # a idle for 12 s: expired; b for 6 s: kept
    c = store.open(entry, None)
    with pytest.raises(SessionNotFound):
        store.get(a.id, a.secret)
    assert store.get(b.id, b.secret) is b and store.get(c.id, c.secret) is c
    clock.now = 21  # b was touched at 12
    assert store.get(b.id, b.secret) is b
    assert len(store) == 2
    with pytest.raises(WrongSecret):
        store.get(b.id, c.secret)
    with pytest.raises(WrongSecret):
        store.close(b.id, None)
    assert a.planner is not entry.planner  # each session has its own planner
    assert len({a.secret, b.secret, c.secret}) == 3 and len(a.secret) >= 32


def test_store_caps_sessions_per_client():
    entry = PlannerPool().load().entries["greedy"]
    clock = Clock()
    store = SessionStore(max_sessions=5, ttl_s=10, clock=clock, per_client=2)
    first = store.open(entry, None, "10.0.0.1")
    clock.now = 3
    store.open(entry, None, "10.0.0.1")
    with pytest.raises(SessionLimit) as full:
        store.open(entry, None, "10.0.0.1")
    assert full.value.retry_after_s == 7 and "this client" in str(full.value)  # the first expires at 10
    store.open(entry, None, "10.0.0.2")
    store.close(first.id, first.secret)
    store.open(entry, None, "10.0.0.1")  # a closed session frees its client's place


def test_step_rule():
    entry = PlannerPool().load().entries["greedy"]
    session = SessionStore(2, 10).open(entry, None)
    assert SessionStore.check_step(session, 0) is False
    with pytest.raises(StepConflict):
        SessionStore.check_step(session, 1)
    session.last_step, session.last_answer = 0, {"move": "north"}
    assert SessionStore.check_step(session, 0) is True
    assert SessionStore.check_step(session, 1) is False
    with pytest.raises(StepConflict):
        SessionStore.check_step(session, 2)
