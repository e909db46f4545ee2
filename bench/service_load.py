"""Load benchmark of the planner service against a bare FastAPI echo endpoint, same machine, same run.

    .venv/bin/python bench/service_load.py [--seconds 5] [--connections 32]

Starts ``uvicorn service.app:app`` (one worker) on 127.0.0.1 and drives it from a second process
(a minimal keep-alive HTTP/1.1 client on asyncio, so the driver costs the server as little CPU as
possible) at 32 concurrent connections with real observations recorded from ``diurnal.yaml``:
single requests for greedy, tsp and dqn (skipped with a note when the service has no dqn; measured
with untrained weights of the default network while no trained model ships), and 256-observation
batches for dqn. Then the same greedy traffic again while one more client sends, in a loop, the most
expensive requests the service's default limits allow (service.settings: a new maximal relay layout
every request, single or a full batch, for greedy, tsp and dqn): the normal traffic's p99 against the
same traffic alone (floor: at most 3x). Then it starts a bare FastAPI app whose one endpoint echoes
the body, and drives it with the same bodies: the baseline; and the same echo as a framework-less
ASGI app, for reference (the service's decision endpoints are answered below FastAPI). Every loop is
bounded in time and count. The last line is one JSON object; floors are reported, never asserted.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import random
import subprocess
import sys
import time
from pathlib import Path

import orjson

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from service.testing import HOST, ServiceProcess, sample_observations, untrained_dqn_model  # noqa: E402

BATCH = 256
FLOORS = {"greedy_rps": 1500, "greedy_p99_ms": 10.0, "single_vs_echo": 0.5, "dqn_batch_obs_per_s": 20000,
          "p99_under_attack_vs_alone": 3.0}

try:  # the echo baseline app: `uvicorn service_load:echo_app --app-dir bench`
    from fastapi import FastAPI, Request
    from starlette.responses import Response

    echo_app = FastAPI()

    @echo_app.post("/echo")
    async def echo(request: Request) -> Response:
        return Response(await request.body(), media_type="application/json")
except ImportError:  # pragma: no cover
    echo_app = None


async def raw_echo_app(scope, receive, send):
    """The same echo without any framework (uvicorn + ASGI only): the transport's own cost. The
    service's decision endpoints are answered below FastAPI, so this is their fair baseline too."""
    if scope["type"] != "http":
        return
    body, more = b"", True
    while more:
        message = await receive()
        body += message.get("body", b"")
        more = message.get("more_body", False)
    await send({"type": "http.response.start", "status": 200,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
    await send({"type": "http.response.body", "body": body})


# --- observations -------------------------------------------------------------------------------


def recorded_observations(count: int) -> list[bytes]:
    """``count`` observations (JSON) spread over one greedy episode of diurnal.yaml."""
    return [o.model_dump_json().encode() for o in sample_observations(count=count)]


def single_body(planner: str, obs: bytes) -> bytes:
    return b'{"planner":' + orjson.dumps(planner) + b',"observation":' + obs + b"}"


def batch_body(planner: str, observations: list[bytes]) -> bytes:
    return b'{"planner":' + orjson.dumps(planner) + b',"observations":[' + b",".join(observations) + b"]}"


def _layout(obs: dict, rng: random.Random, relays: int, grid: int, range_cells: float, spots: int) -> dict:
    d = json.loads(json.dumps(obs))
    d.update(grid_size=grid, range_cells=range_cells, position=[rng.randrange(grid), rng.randrange(grid)])
    d["relays"] = {"id": list(range(relays)), "x": [rng.randrange(grid) for _ in range(relays)],
                   "y": [rng.randrange(grid) for _ in range(relays)],
                   "buffered_bits": [float(rng.randrange(1, 10**6)) for _ in range(relays)],
                   "capacity_bits": [2e6] * relays, "collected_bits": [0.0] * relays,
                   "last_collected_s": [None] * relays, "last_visited_s": [float(i) for i in range(relays)]}
    d["safe_spots"] = [[rng.randrange(grid), rng.randrange(grid)] for _ in range(spots)]
    return d


def hostile_requests(kind: str, obs: dict, count: int = 48) -> list[bytes]:
    """``count`` distinct requests (each a new layout: no cache helps) at the default limits."""
    from planners import make_planner
    from service.limits import disk_cells
    from service.settings import ServiceSettings

    s = ServiceSettings()
    rng = random.Random(kind)
    grid, spots = s.max_grid_size, s.max_safe_spots
    planner = kind.split("-")[0]
    if kind != "greedy-single":
        costly = make_planner(planner).costly  # the service's smaller limits apply to it (lookahead)
        n, points = s.batch_limit(planner, costly), s.points_limit(planner, costly)
    out = []
    for _ in range(count):
        if kind == "greedy-single":  # the biggest range table: relays x disk cells at the limit
            relays = max(1, s.max_layout_cells // disk_cells(s.max_range_cells))
            body = single_body("greedy", orjson.dumps(_layout(obs, rng, relays, grid, s.max_range_cells, spots)))
            out.append(http_request("/v1/next-move", body))
            continue
        per = min(s.max_relays + 2, points // n)  # relays + safe spots per observation
        relays, few = per - 2, 2
        if kind == "tsp-batch":  # as many new tours as allowed, each as big as allowed
            relays = min(relays, s.max_tsp_relays)
            layouts = [_layout(obs, rng, relays, grid, 0.0, few) for _ in range(s.max_tsp_tours)]
        elif kind in ("greedy-batch", "lookahead-batch"):  # one new layout as big as allowed, observations spread
            radius = next(r for r in range(int(s.max_range_cells), -1, -1) if relays * disk_cells(r) <= s.max_layout_cells)
            layouts = [_layout(obs, rng, relays, grid, float(radius), few)]
        else:  # dqn-batch: the biggest encoder tables allowed (grid^2 x (relays + 1) cells)
            g = min(grid, int((s.max_learned_table_cells / (relays + 1)) ** 0.5))
            layouts = [_layout(obs, rng, relays, g, 0.0, few)]
        batch = []
        for i in range(n):
            o = dict(layouts[i % len(layouts)])
            o["position"] = [rng.randrange(o["grid_size"]), rng.randrange(o["grid_size"])]
            batch.append(orjson.dumps(o))
        out.append(http_request("/v1/next-moves", batch_body(planner, batch)))
    return out


def http_request(path: str, body: bytes) -> bytes:
    head = f"POST {path} HTTP/1.1\r\nHost: {HOST}\r\nContent-Type: application/json\r\nContent-Length: {len(body)}\r\n\r\n"
    return head.encode() + body


# --- the driver (runs in its own process) ---------------------------------------------------------


async def _connection(port: int, requests: list[bytes], offset: int, deadline: float, limit: int,
                      latencies: list[float], statuses: dict) -> None:
    reader, writer = await asyncio.open_connection(HOST, port)
    i, n = offset, len(requests)
    try:
        while time.perf_counter() < deadline and len(latencies) < limit:
            t0 = time.perf_counter()
            writer.write(requests[i % n])
            head = await reader.readuntil(b"\r\n\r\n")
            status = int(head[9:12])
            length = 0
            for line in head.split(b"\r\n"):
                if line[:15].lower() == b"content-length:":
                    length = int(line[15:])
                    break
            await reader.readexactly(length)
            latencies.append(time.perf_counter() - t0)
            statuses[status] = statuses.get(status, 0) + 1
            i += 1
    finally:
        writer.close()


def _pct(latencies: list[float], q: float) -> float | None:
    return round(1000 * latencies[min(len(latencies) - 1, int(q * len(latencies)))], 3) if latencies else None


async def _drive(port: int, requests: list[bytes], connections: int, seconds: float, limit: int,
                 warmup_s: float, attack: list[bytes] | None = None) -> dict:
    if warmup_s > 0:
        await asyncio.gather(*(
            _connection(port, requests, c, time.perf_counter() + warmup_s, limit, [], {}) for c in range(connections)
        ))
    latencies: list[float] = []
    statuses: dict = {}
    attack_latencies: list[float] = []
    attack_statuses: dict = {}
    t0 = time.perf_counter()
    tasks = [_connection(port, requests, c * 7, t0 + seconds, limit, latencies, statuses) for c in range(connections)]
    if attack:  # one more client, sending the expensive requests back to back
        tasks.append(_connection(port, attack, 0, t0 + seconds, limit, attack_latencies, attack_statuses))
    await asyncio.gather(*tasks)
    elapsed = time.perf_counter() - t0
    latencies.sort()
    out = {
        "requests": len(latencies),
        "rps": round(len(latencies) / elapsed, 1),
        "p50_ms": _pct(latencies, 0.50),
        "p99_ms": _pct(latencies, 0.99),
        "statuses": {str(k): v for k, v in statuses.items()},
        "connections": connections,
    }
    if attack:
        attack_latencies.sort()
        out["attack"] = {"requests": len(attack_latencies), "p50_ms": _pct(attack_latencies, 0.5),
                         "max_ms": _pct(attack_latencies, 1.0),
                         "statuses": {str(k): v for k, v in attack_statuses.items()}}
    return out


def driver_main(spec_path: str) -> None:
    spec = json.loads(Path(spec_path).read_text())
    requests = [bytes.fromhex(r) for r in spec["requests"]]
    try:
        import uvloop

        uvloop.install()
    except ImportError:
        pass
    attack = [bytes.fromhex(r) for r in spec.get("attack", [])]
    result = asyncio.run(_drive(spec["port"], requests, spec["connections"], spec["seconds"], spec["limit"],
                                spec["warmup_s"], attack))
    sys.stdout.write(json.dumps(result) + "\n")


def drive(port: int, requests: list[bytes], connections: int, seconds: float, tmp: Path, name: str,
          warmup_s: float = 1.0, limit: int = 2_000_000, attack: list[bytes] | None = None) -> dict:
    spec = tmp / f"{name}.json"
    spec.write_text(json.dumps({
        "port": port, "requests": [r.hex() for r in requests], "connections": connections,
        "seconds": seconds, "limit": limit, "warmup_s": warmup_s, "attack": [r.hex() for r in attack or []],
    }))
    out = subprocess.run([sys.executable, __file__, "--driver", str(spec)], capture_output=True, text=True,
                         timeout=seconds + warmup_s + 60)
    if out.returncode != 0:
        raise RuntimeError(f"driver failed: {out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


# --- servers -------------------------------------------------------------------------------------


def attack_cases(svc, observations: list[bytes], args, tmp: Path, results: dict, notes: list[str]) -> None:
    """Normal greedy traffic with one client sending the most expensive requests allowed, per kind."""
    normal = [http_request("/v1/next-move", single_body("greedy", o)) for o in observations]
    alone = results["greedy"]["p99_ms"]
    base = orjson.loads(observations[0])
    results["under_attack"] = {}
    for kind in ("greedy-single", "greedy-batch", "tsp-batch", "dqn-batch", "lookahead-batch"):
        planner = kind.split("-")[0]
        if planner not in results and planner not in ("greedy", "lookahead"):
            notes.append(f"attack {kind}: skipped ({planner} not measured)")
            continue
        attack = hostile_requests(kind, base)
        r = drive(svc.port, normal, args.connections, args.seconds, tmp, f"attack-{kind}", attack=attack)
        r["p99_vs_alone"] = round(r["p99_ms"] / alone, 2) if alone else None
        results["under_attack"][kind] = r
        a = r["attack"]
        print(f"greedy under {kind:>13} attack: {r['rps']:>8.0f} req/s  p99 {r['p99_ms']:.2f} ms "
              f"({r['p99_vs_alone']:.2f}x alone); attacker {a['requests']} requests of {len(attack[0]) // 1024} KiB, "
              f"p50 {a['p50_ms']} ms, statuses {a['statuses']}", flush=True)


def get_json(url: str) -> dict:
    import httpx

    return httpx.get(url, timeout=10).json()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="measured seconds per case (after 1 s warm-up)")
    ap.add_argument("--connections", type=int, default=32)
    ap.add_argument("--batch-connections", type=int, default=4)
    ap.add_argument("--dqn-model", type=Path, help="model for the dqn planner (default: the shipped one)")
    args = ap.parse_args()

    import tempfile

    tmp = Path(tempfile.mkdtemp(prefix="service_load-"))
    observations = recorded_observations(512)
    obs_size = sum(map(len, observations)) / len(observations)
    print(f"{len(observations)} observations from diurnal.yaml, mean {obs_size:.0f} bytes", flush=True)
    results: dict = {"connections": args.connections, "seconds": args.seconds}
    notes: list[str] = []

    env = {"COLLECTOR_SIM_DQN_MODEL_PATH": str(args.dqn_model)} if args.dqn_model else {}
    with ServiceProcess("service.app:app", env=env) as svc:
        planners = {p["name"]: p for p in get_json(svc.url + "/v1/planners")["planners"]}
    dqn = planners.get("dqn", {})
    if not args.dqn_model and dqn and not dqn.get("available") and "no model there" in (dqn.get("error") or ""):
        env = {"COLLECTOR_SIM_DQN_MODEL_PATH": str(untrained_dqn_model(tmp))}
        notes.append("dqn: no shipped model yet; measured with untrained weights of the default 256x256 network")
        print(notes[-1], flush=True)

    with ServiceProcess("service.app:app", env=env) as svc:
        planners = {p["name"]: p for p in get_json(svc.url + "/v1/planners")["planners"]}
        for name in ("greedy", "tsp", "dqn"):
            if not planners.get(name, {}).get("available"):
                why = planners.get(name, {}).get("error") or "not registered"
                notes.append(f"{name}: skipped ({why})")
                print(f"{name}: skipped ({why})", flush=True)
                continue
            reqs = [http_request("/v1/next-move", single_body(name, o)) for o in observations]
            results[name] = r = drive(svc.port, reqs, args.connections, args.seconds, tmp, name)
            print(f"{name:>8}: {r['rps']:>8.0f} req/s  p50 {r['p50_ms']:.2f} ms  p99 {r['p99_ms']:.2f} ms  "
                  f"statuses {r['statuses']}", flush=True)
        if planners.get("dqn", {}).get("available"):
            size = min(BATCH, planners["dqn"]["max_batch"])  # the service's batch limit for dqn
            bodies = [batch_body("dqn", (observations * 2)[i:i + size]) for i in range(0, len(observations), 64)]
            reqs = [http_request("/v1/next-moves", b) for b in bodies]
            r = drive(svc.port, reqs, args.batch_connections, args.seconds, tmp, "dqn_batch")
            answered = r["statuses"].get("200", 0) / max(1, sum(r["statuses"].values()))
            r["obs_per_s"] = round(r["rps"] * size * answered, 1)  # observations answered, not refused
            results["dqn_batch"] = r
            print(f"dqn batch {size}: {r['obs_per_s']:>8.0f} obs/s  ({r['rps']:.1f} req/s, p50 {r['p50_ms']:.1f} ms, "
                  f"{args.batch_connections} connections) statuses {r['statuses']}", flush=True)
        if "greedy" in results:
            attack_cases(svc, observations, args, tmp, results, notes)

    with ServiceProcess("service_load:echo_app", app_dir=ROOT / "bench") as echo_srv:
        reqs = [http_request("/echo", single_body("greedy", o)) for o in observations]
        results["echo"] = r = drive(echo_srv.port, reqs, args.connections, args.seconds, tmp, "echo")
        print(f"{'echo':>8}: {r['rps']:>8.0f} req/s  p50 {r['p50_ms']:.2f} ms  p99 {r['p99_ms']:.2f} ms  (FastAPI)",
              flush=True)
    with ServiceProcess("service_load:raw_echo_app", app_dir=ROOT / "bench") as raw_srv:
        reqs = [http_request("/echo", single_body("greedy", o)) for o in observations]
        results["raw_echo"] = r = drive(raw_srv.port, reqs, args.connections, args.seconds, tmp, "raw_echo")
        print(f"{'raw echo':>8}: {r['rps']:>8.0f} req/s  p50 {r['p50_ms']:.2f} ms  p99 {r['p99_ms']:.2f} ms  "
              "(bare ASGI, no framework)", flush=True)

    echo_rps = results["echo"]["rps"]
    ratios = {f"{n}_vs_echo": round(results[n]["rps"] / echo_rps, 3) for n in ("greedy", "tsp", "dqn") if n in results}
    raw_ratios = {f"{n}_vs_raw_echo": round(results[n]["rps"] / results["raw_echo"]["rps"], 3)
                  for n in ("greedy", "tsp", "dqn") if n in results}
    floors = {
        "greedy_rps": results.get("greedy", {}).get("rps", 0) >= FLOORS["greedy_rps"],
        "greedy_p99": (results.get("greedy", {}).get("p99_ms") or 1e9) <= FLOORS["greedy_p99_ms"],
        "single_vs_echo": all(v >= FLOORS["single_vs_echo"] for v in ratios.values()),
    }
    if "dqn_batch" in results:
        floors["dqn_batch"] = results["dqn_batch"]["obs_per_s"] >= FLOORS["dqn_batch_obs_per_s"]
    attacked = {k: v["p99_vs_alone"] for k, v in results.get("under_attack", {}).items()}
    if attacked:
        floors["p99_under_attack"] = max(attacked.values()) <= FLOORS["p99_under_attack_vs_alone"]
    for k, v in ratios.items():
        print(f"{k}: {v:.2f} (floor {FLOORS['single_vs_echo']})")
    for k, v in raw_ratios.items():
        print(f"{k}: {v:.2f} (no floor: against uvicorn without any framework)")
    print("floors: " + ", ".join(f"{k} {'met' if v else 'MISSED'}" for k, v in floors.items()))
    summary = {
        **{n: {k: results[n][k] for k in ("rps", "p50_ms", "p99_ms")} for n in ("greedy", "tsp", "dqn") if n in results},
        "dqn_batch_obs_per_s": results.get("dqn_batch", {}).get("obs_per_s"),
        "echo": {k: results["echo"][k] for k in ("rps", "p50_ms", "p99_ms")},
        "raw_echo": {k: results["raw_echo"][k] for k in ("rps", "p50_ms", "p99_ms")},
        "ratios": ratios,
        "ratios_vs_raw_echo": raw_ratios,
        "p99_under_attack_vs_alone": attacked,
        "attack_requests_ms": {k: v["attack"]["p50_ms"] for k, v in results.get("under_attack", {}).items()},
        "floors_met": floors,
        "connections": args.connections,
        "notes": notes,
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--driver":
        driver_main(sys.argv[2])
    else:
        main()
