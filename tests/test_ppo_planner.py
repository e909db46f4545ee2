"""ppo-target: the exported MaskablePPO actor decides as the SB3 policy does, never takes a masked
action, is served without stable_baselines3/gymnasium, and is deterministic."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("sb3_contrib")

from planners.dqn.checkpoint import CheckpointError  # noqa: E402
from planners.dqn.macro import Macro, macro_for  # noqa: E402
from planners.dqn.target_env import TargetEnv  # noqa: E402
from planners.ppo.network import read_actor  # noqa: E402
from planners.ppo.planner import MODELS, PPOTargetPlanner  # noqa: E402
from planners.registry import make_planner  # noqa: E402
from simulator.episode import run_episode  # noqa: E402
from simulator.scenario import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(steps=256, seed=3, envs=2, window_s=3600.0, n_steps=64, batch=64, epochs=2)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A MaskablePPO trained for a few hundred macros and its export."""
    from planners.ppo.train import PPOSpec, train

    out = tmp_path_factory.mktemp("ppo")
    model = train(PPOSpec(**TINY), out, ["test"])
    return model, out


def _observations(n_worlds: int = 4, per_world: int = 25):
    """Encoded observations, masks, candidates and Observations from random worlds (hover or not),
    reached by cycling through the open actions so that the masks vary."""
    env = TargetEnv(None, window_s=3 * 3600.0, hover=None)
    feats, masks, cands, obs = [], [], [], []
    for w in range(n_worlds):
        f, info = env.reset(seed=w, options={"world": 100 + w})
        for i in range(per_world):
            feats.append(f), masks.append(info["action_mask"].astype(bool))
            cands.append(env.candidates.copy()), obs.append(env.obs)
            open_ = np.flatnonzero(info["action_mask"])
            f, _, term, trunc, info = env.step(int(open_[i % len(open_)]))
            if term or trunc:
                break
    return np.array(feats), np.array(masks), cands, obs


def test_exported_planner_decides_as_the_sb3_policy(tiny):
    model, out = tiny
    feats, masks, cands, obs = _observations()
    assert (~masks).any(), "no closed action among the observations: the test would not check masking"
    want, _ = model.predict(feats, action_masks=masks, deterministic=True)
    planner = PPOTargetPlanner(model=out / "model")
    got = planner._best(feats, masks)
    assert np.array_equal(got, want)
    # and through the planner's contract: each decision is the macro of the SB3 action
    decided = planner.decide_batch(obs)
    for o, c, a, d in zip(obs, cands, want, decided):
        assert PPOTargetPlanner(model=out / "model").decide(o) == d  # a fresh planner decides alike
        macro = macro_for(int(a), c, o)
        mv = macro.next_move(o)
        if mv is None:  # the target needs no slot: the planner parks instead, as the env does
            macro = Macro("park")
            mv = macro.next_move(o)
        assert d == PPOTargetPlanner._decision(o, macro, mv)

def test_never_picks_a_masked_action(tiny):
    _, out = tiny
    planner = PPOTargetPlanner(model=out / "model")
    rng = np.random.default_rng(0)
    feats = rng.normal(0, 3, size=(2000, planner.meta["obs_dim"])).astype(np.float32)
    masks = rng.uniform(size=(2000, planner.meta["n_actions"])) < 0.3
    masks[np.arange(2000), rng.integers(0, planner.meta["n_actions"], 2000)] = True  # one open at least
    # make the closed actions the most attractive: the largest logit of each row is closed
    logits = planner.net(__import__("torch").from_numpy(feats)).detach().numpy()
    top = logits.argmax(axis=1)
    masks[np.arange(2000), top] = False
    masks[np.arange(2000), (top + 1) % masks.shape[1]] = True
    chosen = planner._best(feats, masks)
    assert masks[np.arange(2000), chosen].all()


def test_export_records_its_metadata(tiny):
    _, out = tiny
    meta = json.loads((out / "model.json").read_text())
    assert meta["format"] == "collector-sim-ppo/1" and meta["encoding_version"] == "targets-v2"
    assert meta["hidden"] == [64, 64] and meta["activation"] == "tanh" and meta["command"] == ["test"]
    assert meta["ppo"]["gamma"] == 0.99 and meta["num_timesteps"] >= TINY["steps"]
    run = json.loads((out / "run.json").read_text())
    assert run["spec"]["hover"] is None and run["slots_per_macro"] > 1


def test_a_plans_v2_policy_is_exported_as_plans_v2(tmp_path):
    """plans-v1 and plans-v2 have the same width: the export takes the name from the run (or
    --encoding), and the export command refuses to guess between them."""
    import shutil

    from planners.ppo.export import main
    from planners.ppo.train import PPOSpec, train

    train(PPOSpec(**{**TINY, "steps": 128}, encoding="plans-v2"), tmp_path / "run", ["test"])
    assert json.loads((tmp_path / "run" / "model.json").read_text())["encoding_version"] == "plans-v2"
    assert main([str(tmp_path / "run" / "ppo.zip"), "--out", str(tmp_path / "a")]) == 0  # from run.json
    assert json.loads((tmp_path / "a.json").read_text())["encoding_version"] == "plans-v2"
    shutil.copy(tmp_path / "run" / "ppo.zip", tmp_path / "bare.zip")
    assert main([str(tmp_path / "bare.zip"), "--out", str(tmp_path / "b")]) == 2  # no run.json: ambiguous
    assert main([str(tmp_path / "bare.zip"), "--out", str(tmp_path / "b"), "--encoding", "plans-v1"]) == 0
    assert json.loads((tmp_path / "b.json").read_text())["encoding_version"] == "plans-v1"


def test_training_is_deterministic(tiny, tmp_path):
    from planners.ppo.train import PPOSpec, train

    train(PPOSpec(**TINY), tmp_path, ["test"])
    a, _, _ = read_actor(tiny[1] / "model")
    b, _, _ = read_actor(tmp_path / "model")
    for (ka, va), (kb, vb) in zip(a.state_dict().items(), b.state_dict().items()):
        assert ka == kb and np.array_equal(va.numpy(), vb.numpy())


def test_a_dqn_model_or_a_missing_one_is_refused(tmp_path):
    with pytest.raises(CheckpointError, match="not a collector-sim PPO model"):
        PPOTargetPlanner(model=ROOT / "planners" / "dqn" / "models" / "target")
    with pytest.raises(CheckpointError, match="no model there"):
        PPOTargetPlanner(model=tmp_path / "nothing")


@pytest.mark.skipif(not (MODELS / "target.safetensors").is_file(), reason="no shipped ppo-target model")
def test_shipped_model_by_name_deterministic():
    s = load_scenario(ROOT / "scenarios" / "diurnal.yaml").with_seed(1)
    p = make_planner("ppo-target")
    assert isinstance(p, PPOTargetPlanner) and p.model_version.startswith("targets-v2@")
    _, m1 = run_episode(s, p, record=False)
    _, m2 = run_episode(s, make_planner("ppo-target"), record=False)
    assert m1 == m2
    assert not m1["depleted"] and m1["collection_ratio"] > 0.5


@pytest.mark.skipif(not (MODELS / "target.safetensors").is_file(), reason="no shipped ppo-target model")
def test_served_without_sb3_or_gymnasium():
    code = (
        "import sys\n"
        "from planners.registry import make_planner\n"
        "from simulator.episode import run_episode\n"
        "from simulator.scenario import load_scenario\n"
        "s = load_scenario('scenarios/paper.yaml').with_seed(1)\n"
        "_, m = run_episode(s, make_planner('ppo-target'), record=False)\n"
        "bad = sorted(k for k in sys.modules if k.split('.')[0] in ('stable_baselines3', 'sb3_contrib', 'gymnasium'))\n"
        "print(bad, m['slots'] > 0)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[] True"


def test_a_ppo_run_records_its_macro_switch_and_its_planner_flies_by_it(tmp_path):
    from planners.ppo.train import PPOSpec, main, train

    assert main(["--out", str(tmp_path / "bad"), "--macro-switch", "1.5"]) == 2
    assert not (tmp_path / "bad").exists()
    train(PPOSpec(**TINY, macro_switch=0.6), tmp_path / "run", ["test"])
    meta = json.loads((tmp_path / "run" / "model.json").read_text())
    assert meta["run"]["macro_switch"] == 0.6
    assert PPOTargetPlanner(model=tmp_path / "run" / "model").macro_switch == 0.6
