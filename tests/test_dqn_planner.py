"""The learned planners: what the env trains is what the planner serves; registry and CLI wiring."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from planners.dqn import checkpoint as ck
from planners.dqn.network import QNetwork
from planners.dqn.planner import DQNPlanner, DQNTargetPlanner
from planners.dqn.target_env import TargetEnv
from planners.registry import make_planner
from simulator.episode import run_episode
from planners.dqn.env import CollectorSimEnv
from simulator.metrics import episode_metrics
from simulator.moves import MOVE_ORDER
from simulator.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


def random_model(tmp: Path, kind: str, seed: int) -> tuple[Path, QNetwork]:
    spec = ck.KINDS[kind]
    torch.manual_seed(seed)
    net = QNetwork(spec["obs_dim"], spec["n_actions"], (32, 32))
    ck.write_model(net, ck.model_meta(kind, {"hidden": [32, 32], "dueling": False}, ["test"]), tmp / kind)
    return tmp / kind, net


def greedy_env_episode(env, net, seed: int):
    features, info = env.reset(seed=0, options={"world_seed": seed})
    while True:
        with torch.no_grad():
            q = net(torch.from_numpy(features[None]))[0].numpy()
        q[~info["action_mask"].astype(bool)] = -np.inf
        features, _, term, trunc, info = env.step(int(np.argmax(q)))
        if term or trunc:
            return episode_metrics(env.sim)


@pytest.mark.parametrize("kind", ["moves", "targets"])
def test_planner_plays_exactly_the_env_episode(tmp_path, kind):
    s = load_scenario("scenarios/burst.yaml").model_copy(update={"horizon_s": 2 * 3600.0}).with_seed(3)
    path, net = random_model(tmp_path, kind, seed=2)
    # (the env trains without dqn-target's end game)
    planner = DQNPlanner(model=path, epsilon=0.0) if kind == "moves" else DQNTargetPlanner(model=path, end_game=False)
    _, served = run_episode(s, planner, record=False)
    env = CollectorSimEnv(s) if kind == "moves" else TargetEnv(s)
    trained = greedy_env_episode(env, net, seed=3)
    for key in ("data_collected_bits", "energy_used_j", "slots", "distance_m", "total_reward"):
        assert served[key] == trained[key], key


def walk_observations(count: int, seed: int = 1) -> list:
    """Observations along a random masked walk through diurnal.yaml, with their action masks."""
    env = CollectorSimEnv("scenarios/diurnal.yaml", window_s=None)
    out = []
    _, info = env.reset(seed=seed)
    rng = np.random.default_rng(0)
    for _ in range(count):
        out.append((env.obs, info["action_mask"].astype(bool)))
        _, _, term, trunc, info = env.step(int(rng.choice(np.flatnonzero(info["action_mask"]))))
    return out


def test_batch_decisions_match_single_decisions(tmp_path):
    path, _ = random_model(tmp_path, "moves", seed=1)
    planner = DQNPlanner(model=path)
    observations = [o for o, _ in walk_observations(40)]
    assert planner.decide_batch(observations) == [planner.decide(o) for o in observations]


def test_four_move_planner_explores_its_share_reproducibly_and_only_open_moves(tmp_path):
    path, _ = random_model(tmp_path, "moves", seed=1)
    walk = walk_observations(1500)
    observations = [o for o, _ in walk]
    greedy = DQNPlanner(model=path, epsilon=0.0).decide_batch(observations)
    planner = DQNPlanner(model=path, epsilon=0.3)
    planner.reset(seed=7)
    chosen = planner.decide_batch(observations)
    assert chosen == planner.decide_batch(observations)  # the same observation, the same move
    order = list(MOVE_ORDER)
    assert all(mask[order.index(d.move)] for d, (_, mask) in zip(chosen, walk))
    # An exploring decision differs from the greedy one with chance 1 - 1/open moves.
    expected = sum(0.3 * (1 - 1 / mask.sum()) for _, mask in walk)
    differ = sum(a != b for a, b in zip(chosen, greedy))
    assert abs(differ - expected) < 4.5 * np.sqrt(expected), (differ, expected)
    planner.reset(seed=8)
    assert planner.decide_batch(observations) != chosen  # another episode seed, other draws
    with pytest.raises(ValueError, match="epsilon"):
        DQNPlanner(model=path, epsilon=1.5)


def test_registry_and_shipped_models_load():
    for name, kind in (("dqn", "moves"), ("dqn-target", "targets")):
        p = make_planner(name)
        assert p.learned and p.meta["kind"] == kind
        assert p.model_path.with_suffix(".safetensors").stat().st_size < 5_000_000


def test_cli_run_with_model_option(tmp_path):
    path, _ = random_model(tmp_path, "targets", seed=0)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-m", "simulator.app.cli", "run", "scenarios/paper.yaml", "-p", "dqn-target",
                        "--model", str(path), "-q", "--no-plots", "-o", str(tmp_path / "out")],
                       cwd=ROOT, env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "out" / "metrics.json").is_file()
