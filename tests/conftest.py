"""Shared fixtures: tiny scenarios, hand-made traffic, and SimPy clock helpers."""

from __future__ import annotations

import copy
from typing import Callable

import numpy as np
import pytest
import simpy

from simulator.model import Simulation
from simulator.moves import Move
from simulator.scenario import Scenario, parse_scenario
from simulator.traffic import TrafficPlan, expand_relays

TINY = {
    "name": "tiny",
    "seed": 3,
    "horizon_s": 600.0,
    "grid": {"size": 5, "cell_m": 100.0},
    "clusters": [
        {"relay": [4, 4], "nodes": 5, "radius_m": 50.0, "traffic": {"profile": "constant", "rate": 0.05}},
        {"relay": [0, 4], "nodes": 5, "radius_m": 50.0, "traffic": {"profile": "constant", "rate": 0.05}},
    ],
    "relays": {"buffer_bits": 100_000},
    "link": {"rate_bps": 50_000.0, "range_cells": 0.0},
    "mobile": {
        "platform": {"type": "uav", "speed_mps": 10.0, "altitude_m": 50.0},
        "battery_j": 200_000.0,
        "start": [0, 0],
        "recharge_power_w": 1000.0,
    },
    "safe_spots": [[0, 0]],
    "moves": ["north", "east", "south", "west", "hover"],
    "reward": {"data_threshold_bits": 1000.0, "energy_threshold_j": 1300.0},
}


def deep_update(base: dict, changes: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in changes.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_update(out[k], v)
        else:
            out[k] = v
    return out


@pytest.fixture
def tiny() -> Callable[..., Scenario]:
    """Factory: the tiny scenario with nested overrides, e.g. tiny(mobile={"battery_j": 5e3})."""

    def make(**changes) -> Scenario:
        return parse_scenario(deep_update(TINY, changes), "tiny")

    return make


def plan_with_arrivals(scenario: Scenario, arrivals: dict[int, list[float]]) -> TrafficPlan:
    """A deterministic TrafficPlan: exactly these packet times per relay, one node per relay,
    no migration, no radio energy."""
    relays = expand_relays(scenario, np.random.default_rng(0))
    k = len(relays)
    times, relay_of = [], []
    for r in range(k):
        ts = sorted(arrivals.get(r, []))
        times += ts
        relay_of += [r] * len(ts)
    t = np.asarray(times, dtype=float)
    rel = np.asarray(relay_of, dtype=np.int64)
    return TrafficPlan(
        relays=relays,
        horizon_s=scenario.horizon_s,
        arrival_time=t,
        arrival_relay=rel,
        arrival_node=rel.copy(),
        arrival_node_energy_j=np.zeros(len(t)),
        seq_start=np.arange(k + 1, dtype=np.int64),
        seq_cluster=np.arange(k, dtype=np.int64),
        seq_position_m=np.zeros((k, 2)),
        switch_time=np.zeros(0),
        switch_start=np.zeros(k + 1, dtype=np.int64),
        node_birth_s=np.zeros(k),
    )


class Scripted:
    """A planner that plays a fixed list of moves, then repeats the last one."""

    def __init__(self, moves: list[str]):
        self.moves = [Move(m) for m in moves]
        self.i = 0
        self.seen = []

    def act(self, obs):
        self.seen.append(obs)
        mv = self.moves[min(self.i, len(self.moves) - 1)]
        self.i += 1
        return mv


@pytest.fixture
def clock():
    """A fresh SimPy Environment plus helpers to advance it and look at a model at exact times."""

    class Clock:
        def __init__(self):
            self.env = simpy.Environment()

        def sim(self, scenario: Scenario, planner, **kw) -> Simulation:
            return Simulation(scenario, planner, env=self.env, **kw)

        def advance(self, until: float) -> float:
            self.env.run(until=until)
            return self.env.now

    return Clock()


@pytest.fixture
def scripted() -> Callable[[list[str]], Scripted]:
    return Scripted
