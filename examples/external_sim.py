"""A stand-alone simulator that asks the collector-sim planner service for every move.

It imports nothing from collector-sim: the protocol is plain JSON over HTTP, so the same loop can
live in ns-3, OMNeT++, a game engine or a robot. Start the service, then run this file:

    uvicorn service.app:app --port 8000
    python examples/external_sim.py --url http://127.0.0.1:8000 --planner greedy --slots 600

The world is deliberately simple (constant-rate relays, one-slot moves, a fixed energy per move,
instant recharge on a safe spot) - it stands for *your* simulator. Each slot it builds the
observation (the service's ``Observation`` schema, see /openapi.json), POSTs it to ``/v1/next-move``,
applies the move, and at the end prints what it collected. With ``--batch N`` it runs N
independent copies of the world and asks for all their moves in one ``/v1/next-moves`` request.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import httpx

GRID, CELL_M, SLOT_S = 12, 100.0, 10.0
BATTERY_J, MOVE_J, HOVER_J, PARK_J = 200_000.0, 1200.0, 1300.0, 0.0
LINK_BPS, RANGE_CELLS = 250_000.0, 1.0
RELAYS = [  # id, cell, data rate (bit/s), buffer (bits)
    (0, (2, 9), 300.0, 2e6),
    (1, (9, 10), 600.0, 2e6),
    (2, (10, 2), 150.0, 2e6),
    (3, (3, 3), 450.0, 2e6),
]
SAFE_SPOTS = [[6, 6]]
MOVES = {"north": (0, 1), "east": (1, 0), "south": (0, -1), "west": (-1, 0), "hover": (0, 0)}


class World:
    def __init__(self, horizon_s: float):
        self.horizon_s = horizon_s
        self.time_s = 0.0
        self.position = [6, 6]
        self.energy_j = BATTERY_J
        self.buffered = [0.0] * len(RELAYS)
        self.collected = [0.0] * len(RELAYS)
        self.last_collected = [None] * len(RELAYS)
        self.last_visited = [None] * len(RELAYS)
        self.dropped = 0.0

    def observation(self) -> dict:
        """What the mobile node sees, in the service's Observation schema."""
        return {
            "grid_size": GRID, "cell_m": CELL_M, "time_s": self.time_s, "horizon_s": self.horizon_s,
            "slot_s": SLOT_S, "position": list(self.position), "energy_j": self.energy_j,
            "battery_j": BATTERY_J, "move_energy_j": MOVE_J, "hover_energy_j": HOVER_J,
            "park_energy_j": PARK_J, "rx_j_per_bit": 0.0, "link_rate_bps": LINK_BPS,
            "range_cells": RANGE_CELLS, "recharge_below": 1.0,
            "relays": {  # column-wise: one list per attribute, one entry per relay
                "id": [r[0] for r in RELAYS],
                "x": [r[1][0] for r in RELAYS],
                "y": [r[1][1] for r in RELAYS],
                "buffered_bits": list(self.buffered),
                "capacity_bits": [r[3] for r in RELAYS],
                "collected_bits": list(self.collected),
                "last_collected_s": list(self.last_collected),
                "last_visited_s": list(self.last_visited),
            },
            "safe_spots": SAFE_SPOTS,
            "allowed_moves": list(MOVES),
        }

    def apply(self, move: str) -> None:
        dx, dy = MOVES[move]
        x, y = self.position[0] + dx, self.position[1] + dy
        on_pad = self.position in SAFE_SPOTS
        if 0 <= x < GRID and 0 <= y < GRID:
            self.position = [x, y]
        self.energy_j = max(0.0, self.energy_j - (PARK_J if move == "hover" and on_pad else HOVER_J if move == "hover" else MOVE_J))
        self.time_s += SLOT_S
        for k, (_, cell, rate, cap) in enumerate(RELAYS):
            self.buffered[k] += rate * SLOT_S
            if self.buffered[k] > cap:
                self.dropped += self.buffered[k] - cap
                self.buffered[k] = cap
            if (cell[0] - self.position[0]) ** 2 + (cell[1] - self.position[1]) ** 2 <= RANGE_CELLS ** 2:
                self.last_visited[k] = self.time_s
        near = [k for k, (_, c, _, _) in enumerate(RELAYS)
                if (c[0] - self.position[0]) ** 2 + (c[1] - self.position[1]) ** 2 <= RANGE_CELLS ** 2]
        if near:
            k = max(near, key=lambda i: self.buffered[i])
            bits = min(self.buffered[k], LINK_BPS * SLOT_S)
            if bits > 0:
                self.buffered[k] -= bits
                self.collected[k] += bits
                self.last_collected[k] = self.time_s
        if self.position in SAFE_SPOTS:
            self.energy_j = BATTERY_J  # instant recharge: this toy world keeps it simple

    @property
    def done(self) -> bool:
        return self.energy_j <= 0 or self.time_s + SLOT_S > self.horizon_s


def ask(client: httpx.Client, planner: str, worlds: list[World]) -> list[str]:
    if len(worlds) == 1:
        r = client.post("/v1/next-move", json={"planner": planner, "observation": worlds[0].observation()})
    else:
        r = client.post("/v1/next-moves", json={"planner": planner, "observations": [w.observation() for w in worlds]})
    if r.status_code != 200:
        sys.exit(f"the service answered {r.status_code}: {r.text[:500]}")
    body = r.json()
    return [body["move"]] if len(worlds) == 1 else [d["move"] for d in body["decisions"]]


def main() -> None:
    ap = argparse.ArgumentParser(description="a toy simulator driven by the planner service")
    ap.add_argument("--url", default="http://127.0.0.1:8000")
    ap.add_argument("--planner", default="greedy")
    ap.add_argument("--slots", type=int, default=600, help="at most this many slots")
    ap.add_argument("--batch", type=int, default=1, help="independent worlds stepped together")
    ap.add_argument("--show", action="store_true", help="print the first request and response bodies")
    args = ap.parse_args()

    headers = {"X-API-Key": os.environ["COLLECTOR_SIM_API_KEY"]} if os.environ.get("COLLECTOR_SIM_API_KEY") else {}
    worlds = [World(horizon_s=args.slots * SLOT_S) for _ in range(args.batch)]
    moves_seen: dict[str, int] = {}
    try:
        with httpx.Client(base_url=args.url, headers=headers, timeout=30) as client:
            if args.show:
                request = {"planner": args.planner, "observation": worlds[0].observation()}
                print("request:", json.dumps(request))
                print("response:", client.post("/v1/next-move", json=request).text)
            for _ in range(args.slots):
                live = [w for w in worlds if not w.done]
                if not live:
                    break
                for world, move in zip(live, ask(client, args.planner, live)):
                    world.apply(move)
                    moves_seen[move] = moves_seen.get(move, 0) + 1
    except httpx.HTTPError as e:
        sys.exit(f"cannot reach the planner service at {args.url}: {e}")
    summary = {
        "planner": args.planner,
        "worlds": len(worlds),
        "slots": int(worlds[0].time_s / SLOT_S),
        "collected_bits": sum(sum(w.collected) for w in worlds),
        "dropped_bits": sum(w.dropped for w in worlds),
        "depleted": sum(w.energy_j <= 0 for w in worlds),
        "moves": moves_seen,
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
