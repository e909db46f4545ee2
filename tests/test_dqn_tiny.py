"""A tiny deterministic world (5x5 grid, one relay, one safe spot) and learning on it.

The optimal return is computed independently by exhaustive dynamic programming over the real
simulator (states deduplicated by position, energy and buffers), then the DQN must reach it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from planners.dqn.agent import DQNConfig
from planners.dqn.train import RunSpec, Trainer, make_env, run_greedy_episode
from simulator.model import Simulation
from simulator.moves import Move
from simulator.scenario import parse_scenario
from simulator.traffic import build_traffic

SLOTS = 8


def tiny_data(slots: int = SLOTS) -> dict:
    return {
        "name": "tiny",
        "seed": 3,
        "horizon_s": 40.0 * slots,
        "grid": {"size": 5, "cell_m": 20.0},
        "clusters": [{"relay": [2, 1], "nodes": 10, "radius_m": 10.0,
                      "traffic": {"profile": "constant", "rate": 1.0}}],
        "relays": {"buffer_bits": 10_000_000},
        "link": {"rate_bps": 250_000.0, "range_cells": 0.0},
        "mobile": {"platform": {"type": "ugv", "speed_mps": 0.5, "move_j_per_m": 25.0, "idle_w": 5.0},
                   "battery_j": 1_000_000.0, "start": [0, 0], "recharge_power_w": 100.0, "recharge_below": 0.01},
        "safe_spots": [[0, 0]],
        "moves": ["north", "east", "south", "west"],
        "reward": {"data_threshold_bits": 50_000.0, "energy_threshold_j": 1000.0, "r_ed": 1.0, "r_ee": 0.0,
                   "r_move": -0.1},
    }


def tiny_scenario(slots: int = SLOTS):
    return parse_scenario(tiny_data(slots), "tiny")


def write_tiny(folder: Path, slots: int = SLOTS) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "tiny.yaml"
    path.write_text(yaml.safe_dump(tiny_data(slots)), encoding="utf-8")
    return path


def optimal_return(scenario) -> float:
    """Best total reward over all move sequences, by DP over distinct simulator states."""
    plan = build_traffic(scenario)
    moves = [Move(m) for m in scenario.moves]

    def replay(seq):
        sim = Simulation(scenario, None, plan=plan, record=False)
        sim.begin()
        for mv in seq:
            sim.step(mv)
        return sim

    frontier = {(): 0.0}
    best_final = -np.inf
    while frontier:
        nxt: dict = {}
        keys: dict = {}
        for seq, _ in frontier.items():
            for mv in moves:
                sim = replay(seq + (mv,))
                if sim.done:
                    best_final = max(best_final, sim.total_reward)
                    continue
                key = (sim.position, round(sim.energy_j, 6), tuple(sim.bank.buffered_bits.tolist()))
                if key not in keys or sim.total_reward > keys[key][0]:
                    keys[key] = (sim.total_reward, seq + (mv,))
        for total, seq in keys.values():
            nxt[seq] = total
        frontier = nxt
    return float(best_final)


def tiny_trainer(tmp: Path, steps: int, seed: int = 0, kind: str = "moves", **cfg_overrides) -> Trainer:
    path = write_tiny(tmp)
    spec = RunSpec(kind=kind, scenarios=[str(path)], random_worlds=False, window_s=None, reward="paper",
                   steps=steps, seed=seed, eval_every=max(1, steps // 4), eval_scenarios=[str(path)], eval_seeds=[1],
                   checkpoint_every=max(1, steps // 4))
    cfg = DQNConfig(**{**dict(hidden=(64, 64), gamma=0.95, lr=2e-3, batch=32, memory=5000, target_every=100,
                              train_every=1, learning_starts=200, eps_decay=0.97, eps_expt=0.05, envs=2, n_step=1),
                       **cfg_overrides})
    return Trainer(spec, cfg, tmp / "run", ["test"])


def test_optimal_return_search_is_sound():
    s = tiny_scenario()
    best = optimal_return(s)
    # Hand check: 2 empty moves to reach the relay cell, collect on arrival, then alternate off/on.
    assert best == pytest.approx(-0.1 - 0.1 + 1.0 - 0.1 + 1.0 - 0.1 + 1.0 - 0.1)


@pytest.mark.parametrize("kind", ["moves", "map-moves"])  # the MLP's features and dqn-map's maps
def test_dqn_reaches_the_optimal_return_on_the_tiny_world(tmp_path, kind):
    best = optimal_return(tiny_scenario())
    trainer = tiny_trainer(tmp_path, steps=1600, seed=0, kind=kind)
    env = make_env(trainer.spec, trainer.spec.eval_scenarios[0])
    untrained = run_greedy_episode(trainer.agent, env, 1)["return"]
    trainer.run()
    evals = [r["eval_return"] for r in trainer.log_rows if "eval_return" in r]
    assert untrained < best - 0.5  # the untrained network is far from optimal ...
    assert evals[-1] == pytest.approx(best, abs=1e-6)  # ... the trained one is optimal


def test_training_episodes_are_windows_and_evaluation_the_whole_horizon(tmp_path):
    spec = RunSpec(kind="targets", random_worlds=True, window_s=3600.0, end_window_p=0.5, steps=10, seed=1,
                   eval_scenarios=["scenarios/paper.yaml"], eval_seeds=[1])
    t = Trainer(spec, DQNConfig(hidden=(8,), envs=6, learning_starts=10**6), tmp_path, ["test"])
    t._start_all()
    spans = [(s.env.sim.start_s, s.env.sim.stop_s, s.env.sim.scenario.horizon_s, s.env.sim.scenario.slot_s) for s in t.slots]
    # an hour, or (an end window) to the horizon itself, at most a slot more
    assert all(stop - start == 3600.0 or (stop == horizon and 3600.0 <= stop - start < 3600.0 + slot)
               for start, stop, horizon, slot in spans)
    assert len({span[0] for span in spans}) > 1
    assert any(stop == horizon and stop - start > 3600.0 for start, stop, horizon, _ in spans)  # an end window reaches the horizon
    env = make_env(spec, "scenarios/paper.yaml", window_s=spec.eval_window_s)
    env.reset(seed=0)
    assert (env.sim.start_s, env.sim.stop_s) == (0.0, env.sim.scenario.horizon_s)
