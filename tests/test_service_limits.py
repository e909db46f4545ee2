"""Hostile but well-formed clients against the real service (uvicorn on loopback, started as
``python -m service`` starts it): requests whose work would exceed the limits get their 4xx at
once, layouts at the limit do not grow the worker's memory without bound, and slow, idle or too
many connections are cut. The time bounds are generous (a loaded 2-core machine); without the
limits these requests took from 3 s to over a minute, or never ended."""

from __future__ import annotations

import json
import socket
import time

import httpx
import pytest

from tests.service_support import base, client, issue_locs, layout, shared_observations, shared_svc  # noqa: F401

HOST = "127.0.0.1"


def metric(client: httpx.Client, name: str) -> float:
    for line in client.get("/metrics").text.splitlines():
        if line.startswith(name + " "):
            return float(line.rsplit(" ", 1)[1])
    raise AssertionError(f"no metric {name}")


def timed_post(client, path: str, payload: dict) -> tuple[httpx.Response, float]:
    t0 = time.monotonic()
    r = client.post(path, json=payload)
    return r, time.monotonic() - t0


@pytest.mark.parametrize("planner,relays,grid,range_cells,spots,loc", [
    ("greedy", 1000, 10_000, 20.0, 2, ["grid_size"]),           # the issue's 36 KB body: 2.9 s, +310 MB before
    ("greedy", 200, 1000, 20.0, 2, ["range_cells"]),          # relays x disk over the layout cells
    ("greedy", 10, 10_000, 5.0, 2, ["grid_size"]),
    ("greedy", 10, 100, 50.0, 2, ["range_cells"]),
    ("greedy", 100, 1000, 1.0, 300, ["safe_spots"]),          # relays x safe spots
    ("tsp", 6000, 1000, 0.0, 2, ["relays", "id"]),            # a tour per new relay set: 15 s, 2 GB before
    ("tsp", 15, 1000, 0.0, 2, ["relays", "id"]),              # above the exact solver's cheap range
    ("random", 1000, 1000, 20.0, 2, ["relays", "id"]),
    ("ckpt_ok", 10, 100, 0.0, 2, ["grid_size"]),              # a learned planner: 100^2 x 11 encoder cells
    ("lookahead-macro", 10, 300, 0.0, 2, ["grid_size"]),      # not learned, but it builds dqn-target's encoder tables
])
def test_work_over_the_limits_is_422_at_once(client, base, planner, relays, grid, range_cells, spots, loc):
    rss = metric(client, "process_resident_memory_bytes")
    obs = layout(base, relays, grid, range_cells, spots)
    r, seconds = timed_post(client, "/v1/next-move", {"planner": planner, "observation": obs})
    if r.status_code == 413:  # over the test server's 300 kB body limit: refused even earlier
        return
    assert ["body", "observation", *loc] in issue_locs(r)
    assert "limit" in r.json()["detail"][0]["msg"] or "at most" in r.json()["detail"][0]["msg"]
    assert seconds < 2.0
    assert metric(client, "process_resident_memory_bytes") - rss < 30e6


def test_batches_are_bounded_in_layouts_relays_and_tours(client, base):
    big = [layout(base, 3, 1000, 20.0, seed=i) for i in range(3)]  # each near the limit, three distinct
    r = client.post("/v1/next-moves", json={"planner": "greedy", "observations": big})
    assert ["body", "observations", 1] in issue_locs(r) and "layouts" in r.json()["detail"][0]["msg"]
    same = [layout(base, 3, 1000, 20.0, seed=0)] * 3  # one layout, asked three times: fine
    assert client.post("/v1/next-moves", json={"planner": "greedy", "observations": same}).status_code == 200
    many = [layout(base, 85, 1000, 0.0, seed=i % 2) for i in range(48)]  # 87 relays and safe spots each
    r = client.post("/v1/next-moves", json={"planner": "greedy", "observations": many})
    assert ["body", "observations", 2048 // 87] in issue_locs(r) and "2048" in r.json()["detail"][0]["msg"]
    tours = [layout(base, 14, 1000, 0.0, seed=i) for i in range(3)]
    r = client.post("/v1/next-moves", json={"planner": "tsp", "observations": tours})
    assert ["body", "observations", 2] in issue_locs(r) and "tsp tours" in r.json()["detail"][0]["msg"]
    assert client.post("/v1/next-moves", json={"planner": "tsp", "observations": tours[:2]}).status_code == 200


def test_costly_planners_have_smaller_batches(client, shared_observations):
    batch = [o.model_dump(mode="json") for o in shared_observations[:9]]
    r = client.post("/v1/next-moves", json={"planner": "lookahead", "observations": batch})
    assert ["body", "observations"] in issue_locs(r) and "lookahead" in r.json()["detail"][0]["msg"]
    r = client.post("/v1/next-moves", json={"planner": "lookahead", "observations": batch[:8]})
    assert r.status_code == 200 and len(r.json()["decisions"]) == 8
    wide = [layout(batch[0], 126, 100, 0.0, seed=1)] * 5  # 5 x 128 relays and safe spots: over 512
    r = client.post("/v1/next-moves", json={"planner": "lookahead", "observations": wide})
    assert ["body", "observations", 4] in issue_locs(r) and "512" in r.json()["detail"][0]["msg"]
    assert client.post("/v1/next-moves", json={"planner": "greedy", "observations": wide}).status_code == 200


def test_many_layouts_at_the_limit_keep_memory_bounded(client, base):
    """The per-layout tables are an LRU bounded in bytes (64 MiB by default): a client sending a
    new maximal layout every request cannot grow the worker past it (before: +310 MB each, up to
    256 of them)."""
    rss = metric(client, "process_resident_memory_bytes")
    for i in range(100):  # 100 x ~0.9 MB of tables
        obs = layout(base, 3, 1000, 20.0, seed=1000 + i)
        r, seconds = timed_post(client, "/v1/next-move", {"planner": "greedy", "observation": obs})
        assert r.status_code == 200 and seconds < 2.0, r.text
    assert metric(client, "collector_sim_layout_cache_bytes") <= 64 * 2**20
    assert metric(client, "process_resident_memory_bytes") - rss < 120e6


def test_many_learned_layouts_keep_memory_bounded(client, base):
    """The learned planners' encoder tables are an LRU bounded in bytes too (64 MiB by default):
    a new maximal layout for dqn-target every request (128 x 128 cells x 2 = the learned-table limit,
    about 4 MB of tables each) cannot grow the worker past it (before: +4.5 MB a layout, all
    kept up to 64 layouts, and 2.5 kB more per cell visited)."""
    rss = metric(client, "process_resident_memory_bytes")
    for i in range(60):
        obs = layout(base, 1, 128, 0.0, seed=2000 + i)
        batch = [{**obs, "position": [i, j]} for j in range(0, 128, 16)]  # cells visited too
        r = client.post("/v1/next-moves", json={"planner": "dqn-target", "observations": batch})
        assert r.status_code == 200, r.text
    assert 0 < metric(client, "collector_sim_encoder_cache_bytes") <= 64 * 2**20
    assert metric(client, "process_resident_memory_bytes") - rss < 150e6


def raw(port: int) -> socket.socket:
    s = socket.create_connection((HOST, port))
    s.settimeout(10)
    return s


def read_all(s: socket.socket) -> bytes:
    data = b""
    while True:
        try:
            chunk = s.recv(65536)
        except (ConnectionResetError, TimeoutError):
            return data
        if not chunk:
            return data
        data += chunk


def test_a_connection_that_sends_nothing_is_closed(shared_svc):
    sockets = [raw(shared_svc.port) for _ in range(50)]
    t0 = time.monotonic()
    answers = [read_all(s) for s in sockets]
    assert time.monotonic() - t0 < 8  # header timeout of the test server: 2 s
    assert all(a == b"" or a.startswith(b"HTTP/1.1 408") for a in answers)
    for s in sockets:
        s.close()


def test_trickled_headers_and_bodies_get_408(shared_svc):
    s = raw(shared_svc.port)
    t0 = time.monotonic()
    s.sendall(b"POST /v1/next-move HTTP/1.1\r\nHost: x\r\n")
    try:
        for _ in range(20):  # one header byte every 0.4 s: never complete
            s.sendall(b"X")
            time.sleep(0.4)
    except (BrokenPipeError, ConnectionResetError):
        pass
    answer = read_all(s)
    assert answer.startswith(b"HTTP/1.1 408") and b"headers" in answer
    assert time.monotonic() - t0 < 8
    s.close()
    s = raw(shared_svc.port)
    t0 = time.monotonic()
    s.sendall(b"POST /v1/next-move HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
              b"Content-Length: 100000\r\n\r\n{")
    try:
        for _ in range(20):
            s.sendall(b" ")
            time.sleep(0.4)
    except (BrokenPipeError, ConnectionResetError):
        pass
    answer = read_all(s)
    assert answer.startswith(b"HTTP/1.1 408") and b"body" in answer
    assert time.monotonic() - t0 < 8
    s.close()


def test_connections_over_the_cap_get_503_and_the_service_recovers(shared_svc, client):
    held = [raw(shared_svc.port) for _ in range(300)]  # the test server's cap
    try:
        extra = [raw(shared_svc.port) for _ in range(20)]
        answers = [read_all(s) for s in extra]
        assert all(a.startswith(b"HTTP/1.1 503") and b"retry-after" in a.lower() for a in answers), answers[:2]
        for s in extra:
            s.close()
    finally:
        deadline = time.monotonic() + 8  # the held ones are cut by the header timeout
    while time.monotonic() < deadline:
        try:
            if httpx.get(shared_svc.url + "/healthz", timeout=2).status_code == 200:
                break
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    assert httpx.get(shared_svc.url + "/healthz", timeout=2).status_code == 200
    assert metric(client, "process_open_fds") < 150
    for s in held:
        s.close()


def test_a_body_announcing_more_than_the_limit_is_413_before_it_is_sent(shared_svc):
    s = raw(shared_svc.port)
    s.sendall(b"POST /v1/next-moves HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
              b"Content-Length: 999999999\r\n\r\n")
    assert read_all(s).startswith(b"HTTP/1.1 413")
    s.close()


def test_stalled_connections_do_not_hold_up_other_clients(shared_svc, client, base):
    idle = [raw(shared_svc.port) for _ in range(100)]
    try:
        payload = json.dumps({"planner": "greedy", "observation": base})
        t0 = time.monotonic()
        for _ in range(20):
            r = client.post("/v1/next-move", content=payload, headers={"content-type": "application/json"})
            assert r.status_code == 200
        assert time.monotonic() - t0 < 5
    finally:
        for s in idle:
            s.close()


def test_an_expensive_connection_waits_its_turn_and_cheap_ones_never_do():
    """The guard's fair share: after a decision that took c seconds, that connection's next one
    waits c x (1/share - 1); a cheap decision leaves no wait behind."""
    import asyncio

    from starlette.responses import Response

    from service.guard import Guard

    def expensive(body):
        time.sleep(0.02)
        return Response(b"{}", media_type="application/json")

    def cheap(body):
        return Response(b"{}", media_type="application/json")

    guard = Guard(None, api_key=None, max_body_bytes=1000, fast={("POST", "/x"): expensive, ("POST", "/y"): cheap},
                  fair_share=0.25)
    sent = []

    async def send(message):
        sent.append(message)

    def scope(path, port):
        return {"type": "http", "method": "POST", "path": path, "client": ("127.0.0.1", port),
                "headers": [(b"content-type", b"application/json")]}

    async def receive():
        return {"type": "http.request", "body": b"{}", "more_body": False}

    async def scenario():
        await guard(scope("/y", 1), receive, send)
        assert guard._debt == {}
        await guard(scope("/x", 2), receive, send)
        wait = guard._debt[("127.0.0.1", 2)] - time.monotonic()
        assert 0.04 < wait < 1.0  # 3 x the (at least) 20 ms it took
        t0 = time.monotonic()
        await guard(scope("/y", 1), receive, send)  # another connection: not delayed
        assert time.monotonic() - t0 < 0.03
        t0 = time.monotonic()
        await guard(scope("/y", 2), receive, send)  # the expensive one: waits its turn first
        assert time.monotonic() - t0 >= 0.035

    alone = Guard(None, api_key=None, max_body_bytes=1000, fast={("POST", "/x"): expensive, ("POST", "/y"): cheap},
                  fair_share=0.25)

    async def idle_worker():
        await alone(scope("/x", 3), receive, send)
        t0 = time.monotonic()
        await alone(scope("/y", 3), receive, send)  # in debt, but no other connection to yield to
        assert time.monotonic() - t0 < 0.03

    asyncio.run(scenario())
    asyncio.run(idle_worker())
    assert [m["status"] for m in sent if m["type"] == "http.response.start"] == [200] * 6


def test_the_end_games_rollouts_are_bounded_per_request_and_served_as_in_process(client, shared_svc):
    """dqn-target plays its end game (up to 5 x 100 lookahead decisions) for an observation in the
    last 100 slots that carries recharge_power_w and energy_used_j: a request may hold at most
    max_end_game_observations (2) of them; without the two fields there is no end game to bound."""
    from planners.end_game import EndGame
    from planners.registry import make_planner
    from service.testing import ROOT, sample_observations

    seen = sample_observations(ROOT / "scenarios" / "paper.yaml", count=1000)  # every slot (540)
    late = [o for o in seen if EndGame().plays(o)][:3]
    assert len(late) == 3
    body = [o.model_dump(mode="json") for o in late]
    r = client.post("/v1/next-moves", json={"planner": "dqn-target", "observations": body})
    assert r.status_code == 422 and issue_locs(r) == [["body", "observations", 2]], r.text
    assert "3 observations in the end game" in r.text and "at most 2" in r.text
    r = client.post("/v1/next-moves", json={"planner": "dqn-target", "observations": body[:2]})
    assert r.status_code == 200, r.text
    expected = make_planner("dqn-target").decide_batch(late[:2])
    assert [d["move"] for d in r.json()["decisions"]] == [d.move for d in expected]
    bare = [{**b, "energy_used_j": None} for b in body]
    r = client.post("/v1/next-moves", json={"planner": "dqn-target", "observations": bare})
    assert r.status_code == 200, r.text
    plain = make_planner("dqn-target-no-end-game").decide_batch(late)
    assert [d["move"] for d in r.json()["decisions"]] == [d.move for d in plain]
    # GET /v1/planners says so, and our client splits a batch by it (a review found it sent one request and got 422)
    from simulator.app.remote import RemotePlanner

    listed = {p["name"]: p for p in client.get("/v1/planners").json()["planners"]}
    assert listed["dqn-target"]["end_game"] == {"window_slots": 100, "max_relays": 64, "max_observations": 2}
    assert listed["dqn-target-no-end-game"]["end_game"] is None and listed["greedy"]["end_game"] is None
    remote = RemotePlanner.connect(shared_svc.url, "dqn-target")
    early = [o for o in seen if not EndGame().plays(o)][-2:]
    batch = late + early + late[:1]  # 4 in the end game: 2 + 2 requests, the early two where there is room
    got = remote.decide_batch(batch)
    assert remote.requests == 2 and [d.move for d in got] == [d.move for d in make_planner("dqn-target").decide_batch(batch)]
