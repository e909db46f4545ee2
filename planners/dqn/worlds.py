"""Random worlds for training, so a model learns the task rather than the shipped files.

Each world draws a grid size, relay count and layout, safe spots, traffic profiles (constant,
diurnal with random phase, bursty, piecewise), cluster sizes, migration and sometimes a cluster
that appears later, around the shipped scenarios' ranges (UAV, 2 Mbit buffers, 250 kbit/s link)
and a little beyond them. A world is a validated Scenario, so the model sees nothing the
simulator would not accept from a user.

Reward thresholds follow the shipped scenarios' rule rather than fixed numbers: the energy
threshold is ``ENERGY_MARGIN`` times that world's cruising move energy (``move_energy_j``), so a
cruising slot is frugal and hovering in the air is not, and the data threshold is
``DATA_SHARE`` of the link budget of one slot (50 kbit of 2.5 Mbit for a 10 s UAV slot at
250 kbit/s, as in the shipped UAV files).
"""

from __future__ import annotations

import numpy as np

from simulator.energy import move_energy_j
from simulator.scenario import Scenario, parse_scenario

ENERGY_MARGIN = 1.03  # energy_threshold_j = 1.03 x a cruising slot (1,300 J for the shipped UAV's ~1,260 J)
DATA_SHARE = 0.02  # data_threshold_bits = 2% of the bits the link can carry in one slot


def _traffic(rng: np.random.Generator, nodes: int) -> dict:
    # Mean load per relay roughly 50..600 bit/s, as in the shipped files.
    mean_rate = float(rng.uniform(0.002, 0.02))
    kind = rng.choice(["constant", "diurnal", "diurnal", "bursty", "piecewise"])
    if kind == "constant":
        return {"profile": "constant", "rate": mean_rate}
    if kind == "diurnal":
        return {"profile": "diurnal", "mean_rate": mean_rate, "amplitude": float(rng.uniform(0.3, 1.0)),
                "peak_hour": float(rng.uniform(0, 24))}
    if kind == "bursty":
        return {"profile": "bursty", "base_rate": mean_rate / 10, "burst_rate": float(rng.uniform(0.03, 0.15)),
                "mean_on_s": float(rng.uniform(300, 1800)), "mean_off_s": float(rng.uniform(3600, 14400))}
    times = np.sort(rng.choice(np.arange(1, 24), size=int(rng.integers(2, 6)), replace=False)) * 3600.0
    points = [[0.0, mean_rate]] + [[float(t), float(rng.uniform(0, 2.5) * mean_rate)] for t in times]
    return {"profile": "piecewise", "points": points, "interpolation": str(rng.choice(["step", "linear"])),
            "period_s": 86400.0}


def random_world(rng: np.random.Generator, horizon_s: float = 43200.0, hover: bool = True) -> Scenario:
    m = int(rng.integers(8, 27))
    k = int(rng.integers(2, min(11, m * m // 8) + 1))
    n_safe = int(rng.integers(1, 4))
    cells = rng.choice(m * m, size=k + n_safe, replace=False)
    xy = [[int(c % m), int(c // m)] for c in cells]
    relays, spots = xy[:k], xy[k:]
    clusters = []
    for i, cell in enumerate(relays):
        nodes = int(rng.integers(3, 60))
        late = i > 0 and rng.uniform() < 0.1
        clusters.append({
            "relay": cell, "nodes": nodes, "radius_m": 150.0, "traffic": _traffic(rng, nodes),
            "active_from_s": float(rng.uniform(0, horizon_s / 2)) if late else 0.0,
        })
    data = {
        "name": "random-world",
        "seed": int(rng.integers(2**31)),
        "horizon_s": float(horizon_s),
        "grid": {"size": m, "cell_m": 100.0},
        "clusters": clusters,
        "relays": {"buffer_bits": 2_000_000},
        "link": {"rate_bps": 250_000.0, "range_cells": float(rng.choice([1.0, 1.0, 1.5, 0.0]))},
        "mobile": {
            "platform": {"type": "uav", "speed_mps": 10.0, "altitude_m": 50.0},
            "battery_j": float(rng.uniform(150_000, 700_000)),
            "start": spots[0],
            "recharge_power_w": float(rng.uniform(300, 800)),
        },
        "safe_spots": spots,
        "moves": ["north", "east", "south", "west"] + (["hover"] if hover else []),
        "migration": {"rate_per_node_per_h": float(rng.choice([0.0, 0.05, 0.3, 1.0]))},
        # placeholders; replaced below once the slot length and move energy are known
        "reward": {"data_threshold_bits": 0.0, "energy_threshold_j": 0.0},
    }
    draft = parse_scenario(data, "random-world")
    data["reward"] = reward_thresholds(draft)
    return parse_scenario(data, "random-world")


def reward_thresholds(s: Scenario) -> dict:
    """The paper reward's thresholds for a world, by the shipped scenarios' rule (no randomness)."""
    return {"data_threshold_bits": round(DATA_SHARE * s.link.rate_bps * s.slot_s, 3),
            "energy_threshold_j": round(ENERGY_MARGIN * move_energy_j(s), 3)}
