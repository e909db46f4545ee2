"""Generated worlds for training, model selection and testing, so a model learns the task rather
than the shipped files.

A world draws every axis a user's scenario may vary (docs/dqn.md, "Training worlds"):
- platform: a rotary-wing UAV (5-16 m/s, cells of 50-200 m) or a ground robot (0.3-2 m/s,
  5-40 J/m traction, 2-20 W electronics, cells of 10-50 m), so slots last 2.5 s to about 3 min;
- hover allowed or not (``hover=None`` draws it), link range 0-3 cells;
- link rate 50 kbit/s-1 Mbit/s and relay buffers 0.5-8 Mbit, log-uniform (an order of magnitude
  and more each);
- grid 8-60 cells a side, K = 2-60 relays (at most one cell in eight), 1-5 safe spots;
- traffic: constant, diurnal with random phase, bursty or piecewise, with a mean load that fills
  a buffer in 0.5-30 h (piecewise: about 1.19 times that load on average, see ``_traffic``) (packets sized for about one per node every 100 s); migration, and sometimes a cluster that appears later;
- battery 50-600 cruising moves, a full recharge in 20-300 slots.
A world is a validated Scenario, so the model sees nothing the simulator would not accept.

Three families never share a generator stream: training worlds come from the trainer's own
seeded generator; ``world_family("validation")`` and ``world_family("test")`` are fixed lists
drawn from their own seeds (``FAMILY_SEEDS``). Models are selected on validation worlds and
reported on test worlds; the shipped scenario files are a report, not a selector.

Reward thresholds follow the shipped scenarios' rule rather than fixed numbers: the energy
threshold is ``ENERGY_MARGIN`` times that world's cruising move energy (``move_energy_j``), so a
cruising slot is frugal and hovering in the air is not, and the data threshold is
``DATA_SHARE`` of the link budget of one slot.
"""

from __future__ import annotations

import math

import numpy as np

from simulator.energy import move_energy_j
from simulator.scenario import Scenario, parse_scenario

ENERGY_MARGIN = 1.03  # energy_threshold_j = 1.03 x a cruising slot (1,300 J for the shipped UAV's ~1,260 J)
DATA_SHARE = 0.02  # data_threshold_bits = 2% of the bits the link can carry in one slot
NODE_PACKETS_PER_S = 0.01  # a node's mean packet rate: packets are sized so a world stays cheap to simulate
FAMILY_SEEDS = {"validation": 7_000_001, "test": 9_000_001}
FAMILY_HORIZON_S = 86400.0
RANGES = (0.0, 0.0, 1.0, 1.0, 1.5, 2.0, 3.0)


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _traffic(rng: np.random.Generator, mean_rate: float) -> dict:
    """A rate profile of about ``mean_rate`` packets/s per node: exactly for constant, diurnal and
    bursty; a piecewise table's later points are uniform in 0-2.5 x ``mean_rate``, so its mean is
    about 1.19 x on average (0.14-2.4 x per world; a review measured it, and the generator is kept
    as the shipped models and the validation and test families were drawn from it)."""
    kind = rng.choice(["constant", "diurnal", "diurnal", "bursty", "piecewise"])
    if kind == "constant":
        return {"profile": "constant", "rate": mean_rate}
    if kind == "diurnal":
        return {"profile": "diurnal", "mean_rate": mean_rate, "amplitude": float(rng.uniform(0.3, 1.0)),
                "peak_hour": float(rng.uniform(0, 24))}
    if kind == "bursty":
        on = float(rng.uniform(300, 1800))
        off = on * float(rng.uniform(1.0, 4.0))
        base = mean_rate / 10
        burst = base + (mean_rate - base) * (on + off) / on  # the same mean as the other profiles
        return {"profile": "bursty", "base_rate": base, "burst_rate": burst, "mean_on_s": on, "mean_off_s": off}
    times = np.sort(rng.choice(np.arange(1, 24), size=int(rng.integers(2, 6)), replace=False)) * 3600.0
    points = [[0.0, mean_rate]] + [[float(t), float(rng.uniform(0, 2.5) * mean_rate)] for t in times]
    return {"profile": "piecewise", "points": points, "interpolation": str(rng.choice(["step", "linear"])),
            "period_s": 86400.0}


def _platform(rng: np.random.Generator) -> tuple[dict, float]:
    """(platform, cell side in metres)."""
    if rng.uniform() < 0.5:
        return ({"type": "uav", "speed_mps": float(rng.uniform(5.0, 16.0)), "altitude_m": float(rng.uniform(30, 100))},
                float(rng.uniform(50.0, 200.0)))
    return ({"type": "ugv", "speed_mps": float(rng.uniform(0.3, 2.0)), "move_j_per_m": float(rng.uniform(5.0, 40.0)),
             "idle_w": float(rng.uniform(2.0, 20.0))}, float(rng.uniform(10.0, 50.0)))


def random_world(rng: np.random.Generator, horizon_s: float = 43200.0, hover: bool | None = None,
                 name: str = "random-world") -> Scenario:
    m = int(round(_log_uniform(rng, 8, 60)))
    k = int(round(_log_uniform(rng, 2, min(60, m * m // 8))))
    n_safe = int(rng.integers(1, 6))
    cells = rng.choice(m * m, size=k + n_safe, replace=False)
    xy = [[int(c % m), int(c // m)] for c in cells]
    relays, spots = xy[:k], xy[k:]
    platform, cell_m = _platform(rng)
    buffer_bits = int(_log_uniform(rng, 5e5, 8e6))
    rate_bps = _log_uniform(rng, 5e4, 1e6)
    clusters = []
    for i, cell in enumerate(relays):
        nodes = int(rng.integers(3, max(4, min(40, 400 // k))))
        fill_h = _log_uniform(rng, 0.5, 30.0)  # hours for the cluster's mean load to fill its buffer
        load_bps = buffer_bits / (fill_h * 3600.0)
        packet_bits = int(min(65536, max(256, 2 ** round(math.log2(load_bps / (NODE_PACKETS_PER_S * nodes))))))
        mean_rate = load_bps / packet_bits / nodes
        late = i > 0 and rng.uniform() < 0.1
        clusters.append({
            "relay": cell, "nodes": nodes, "radius_m": float(rng.uniform(1.0, 1.5) * cell_m),
            "traffic": _traffic(rng, mean_rate), "packet_bits": packet_bits,
            "active_from_s": float(rng.uniform(0, horizon_s / 2)) if late else 0.0,
        })
    hover = bool(rng.uniform() < 0.5) if hover is None else hover
    data = {
        "name": name,
        "seed": int(rng.integers(2**31)),
        "horizon_s": float(horizon_s),
        "grid": {"size": m, "cell_m": cell_m},
        "clusters": clusters,
        "relays": {"buffer_bits": buffer_bits},
        "link": {"rate_bps": rate_bps, "range_cells": float(rng.choice(RANGES))},
        # battery and recharge power: placeholders, replaced below from the move energy (large enough
        # for the scenario's own check that a node can leave its pad and come back)
        "mobile": {"platform": platform, "battery_j": 1e9, "start": spots[0], "recharge_power_w": 1.0},
        "safe_spots": spots,
        "moves": ["north", "east", "south", "west"] + (["hover"] if hover else []),
        "migration": {"rate_per_node_per_h": float(rng.choice([0.0, 0.05, 0.3, 1.0]))},
        # placeholders; replaced below once the slot length and move energy are known
        "reward": {"data_threshold_bits": 0.0, "energy_threshold_j": 0.0},
    }
    draft = parse_scenario(data, name)
    move_j = move_energy_j(draft)
    battery = _log_uniform(rng, 50, 600) * move_j
    data["mobile"]["battery_j"] = round(battery, 3)
    data["mobile"]["recharge_power_w"] = round(battery / (_log_uniform(rng, 20, 300) * draft.slot_s), 3)
    data["reward"] = reward_thresholds(draft)
    return parse_scenario(data, name)


def world_family(family: str, count: int, horizon_s: float = FAMILY_HORIZON_S) -> list[Scenario]:
    """The first ``count`` worlds of a fixed family (``validation`` or ``test``), named
    ``<family>-000``...; the same list on every machine."""
    if family not in FAMILY_SEEDS:
        raise ValueError(f"family: must be one of {', '.join(FAMILY_SEEDS)}, got {family!r}")
    rng = np.random.default_rng(FAMILY_SEEDS[family])
    return [random_world(rng, horizon_s=horizon_s, name=f"{family}-{i:03d}") for i in range(count)]


def reward_thresholds(s: Scenario) -> dict:
    """The paper reward's thresholds for a world, by the shipped scenarios' rule (no randomness)."""
    return {"data_threshold_bits": round(DATA_SHARE * s.link.rate_bps * s.slot_s, 3),
            "energy_threshold_j": round(ENERGY_MARGIN * move_energy_j(s), 3)}
