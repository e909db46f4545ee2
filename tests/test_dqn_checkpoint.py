"""Checkpoints and models: round trip, exact resume after SIGKILL, bad files rejected clearly."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from planners.dqn import checkpoint as ck
from planners.dqn.planner import DQNPlanner, load_network
from planners.dqn.train import Trainer
from tests.test_dqn_tiny import tiny_trainer, write_tiny

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "simulator.app.cli"]


def test_model_round_trip(tmp_path):
    t = tiny_trainer(tmp_path, steps=300)
    t.run()
    net, meta = load_network(t.out / "model", "moves")
    x = torch.randn(7, t.obs_dim)
    with torch.no_grad():
        assert torch.equal(net(x), t.agent.policy(x))
    assert meta["encoding_version"] == "moves-v1" and meta["command"] == ["test"]
    planner = DQNPlanner(model=t.out / "model.safetensors")
    assert planner.model_version.startswith("moves-v1")


def test_same_seed_same_learning_curve(tmp_path):
    a = tiny_trainer(tmp_path / "a", steps=600, seed=4)
    b = tiny_trainer(tmp_path / "b", steps=600, seed=4)
    c = tiny_trainer(tmp_path / "c", steps=600, seed=5)
    for t in (a, b, c):
        t.run()
    read = lambda t: (t.out / "log.csv").read_text()
    assert read(a) == read(b)
    assert read(a) != read(c)


def _train_cmd(scenario: Path, out: Path, steps: int) -> list[str]:
    return CLI + ["train", str(scenario), "--planner", "dqn", "--scenario-worlds", "--steps", str(steps),
                  "--seed", "7", "--out", str(out), "--window-h", "0", "--envs", "2", "--hidden", "32,32",
                  "--batch", "16", "--memory", "3000", "--learning-starts", "100", "--eval-every", "500",
                  "--checkpoint-every", "250", "--eps-decay", "0.97", "--train-every", "1"]


def test_resume_after_sigkill_continues_the_same_run(tmp_path):
    scenario = write_tiny(tmp_path, slots=30)
    steps = 1500
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    straight = tmp_path / "straight"
    subprocess.run(_train_cmd(scenario, straight, steps), cwd=ROOT, env=env, check=True, capture_output=True)

    killed = tmp_path / "killed"
    # Below this test's priority, so that on a loaded machine the run cannot finish while the test
    # waits for its turn to kill it.
    proc = subprocess.Popen(["nice", "-n", "10", *_train_cmd(scenario, killed, steps)], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # nice execs: the pid is the run's
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        latest = killed / "latest.json"
        if latest.exists() and json.loads(latest.read_text())["checkpoint"] >= "checkpoint-000000500":
            break
        time.sleep(0.02)
    assert proc.poll() is None, "training finished before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    stopped_at = json.loads((killed / "latest.json").read_text())["checkpoint"]
    assert stopped_at < f"checkpoint-{steps:09d}"
    assert not (killed / "model.json").exists()

    resumed = subprocess.run(CLI + ["train", "--resume", str(killed)], cwd=ROOT, env=env, capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr
    assert (killed / "log.csv").read_text() == (straight / "log.csv").read_text()
    a = ck.read_tensors(killed / "model.safetensors")
    b = ck.read_tensors(straight / "model.safetensors")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.fixture(scope="module")
def saved_model(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("model")
    t = tiny_trainer(tmp, steps=200)
    t.run()
    return t


def _copy_model(src: Path, dst: Path) -> Path:
    dst.mkdir(parents=True, exist_ok=True)
    for suffix in (".safetensors", ".json"):
        (dst / f"m{suffix}").write_bytes((src / f"model{suffix}").read_bytes())
    return dst / "m"


def test_truncated_weights_are_rejected(saved_model, tmp_path):
    stem = _copy_model(saved_model.out, tmp_path)
    w = stem.with_suffix(".safetensors")
    w.write_bytes(w.read_bytes()[: w.stat().st_size // 2])
    with pytest.raises(ck.CheckpointError, match="truncated"):
        DQNPlanner(model=stem)


def test_wrong_encoding_version_is_rejected(saved_model, tmp_path):
    stem = _copy_model(saved_model.out, tmp_path)
    meta = json.loads(stem.with_suffix(".json").read_text())
    meta["encoding_version"] = "moves-v0"
    stem.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(ck.CheckpointError, match="encoding_version"):
        DQNPlanner(model=stem)


def test_wrong_shapes_are_rejected(saved_model, tmp_path):
    stem = _copy_model(saved_model.out, tmp_path)
    meta = json.loads(stem.with_suffix(".json").read_text())
    meta["config"]["hidden"] = [48, 48]
    stem.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(ck.CheckpointError, match="shape"):
        DQNPlanner(model=stem)


@pytest.mark.parametrize("change, message", [
    ({"config": None}, "config must be an object"),
    ({"config": []}, "config must be an object"),
    ({"obs_dim": "float"}, "obs_dim"),  # 129.0 == 129 passed the check, then the network raised TypeError
    ({"n_actions": "float"}, "n_actions"),
    ({"hidden": [-1, 128]}, "positive layer widths"),  # a negative width raised torch's RuntimeError
])
def test_malformed_model_metadata_is_a_checkpoint_error(saved_model, tmp_path, change, message):
    stem = _copy_model(saved_model.out, tmp_path)
    meta = json.loads(stem.with_suffix(".json").read_text())
    for key, value in change.items():
        if key == "hidden":
            meta["config"]["hidden"] = value
        else:
            meta[key] = float(meta[key]) if value == "float" else value
    stem.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(ck.CheckpointError, match=message):
        DQNPlanner(model=stem)


def test_model_of_the_other_kind_is_rejected(saved_model):
    from planners.dqn.planner import DQNTargetPlanner

    with pytest.raises(ck.CheckpointError, match="'moves' model"):
        DQNTargetPlanner(model=saved_model.out / "model")


def test_bad_checkpoint_folder_on_resume(saved_model, tmp_path):
    with pytest.raises(ck.CheckpointError, match="latest.json is missing"):
        Trainer.resume(tmp_path)
    folder = ck.latest_checkpoint(saved_model.out)
    broken = tmp_path / "run"
    broken.mkdir()
    (broken / "latest.json").write_text((saved_model.out / "latest.json").read_text())
    (broken / folder.name).mkdir()
    for f in folder.iterdir():
        (broken / folder.name / f.name).write_bytes(f.read_bytes())
    replay = broken / folder.name / "replay.safetensors"
    replay.write_bytes(replay.read_bytes()[:100])
    with pytest.raises(ck.CheckpointError, match="replay.safetensors"):
        Trainer.resume(broken)


@pytest.mark.parametrize("section, key, value", [("config", "hidden", [-3]), ("run", "window_s", -5.0)])
def test_a_hand_broken_checkpoint_setting_is_a_checkpoint_error_on_resume(saved_model, tmp_path, section, key, value):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(saved_model.out, run)
    meta_file = ck.latest_checkpoint(run) / "checkpoint.json"
    meta = json.loads(meta_file.read_text())
    meta[section][key] = value
    meta_file.write_text(json.dumps(meta))
    with pytest.raises(ck.CheckpointError, match="bad run settings"):  # a traceback from torch or the env
        Trainer.resume(run)


def test_cli_reports_bad_model_and_bad_resume_without_traceback(saved_model, tmp_path):
    stem = _copy_model(saved_model.out, tmp_path)
    stem.with_suffix(".json").write_text("{not json")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run(CLI + ["run", "scenarios/paper.yaml", "-p", "dqn", "--model", str(stem), "-q", "--no-plots",
                              "-o", str(tmp_path / "o")], cwd=ROOT, env=env, capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "not valid JSON" in r.stderr
    r = subprocess.run(CLI + ["train", "--resume", str(tmp_path / "nowhere")], cwd=ROOT, env=env,
                       capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "no such run folder" in r.stderr
    r = subprocess.run(CLI + ["run", "scenarios/paper.yaml", "-p", "greedy", "--model", str(stem), "-q"],
                       cwd=ROOT, env=env, capture_output=True, text=True)
    assert r.returncode == 2 and "does not take a model" in r.stderr


def test_resume_keeps_the_runs_steps_unless_given(saved_model, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(saved_model.out, run)
    assert Trainer.resume(run).spec.steps == 200  # not given: the run's own total
    t = Trainer.resume(run, steps=260)  # given (any value, 100000 included): the new total
    assert (t.spec.steps, t.step) == (260, 200)
    t.run()
    assert t.step == 260 and json.loads((run / "latest.json").read_text())["checkpoint"] == "checkpoint-000000260"


@pytest.mark.parametrize("hidden", ["64,0", "64,x", ","])
def test_train_cli_rejects_bad_hidden_widths(tmp_path, hidden):
    from typer.testing import CliRunner

    from simulator.app.cli import app

    r = CliRunner().invoke(app, ["train", "--out", str(tmp_path / "run"), "--hidden", hidden])
    assert r.exit_code == 2 and "--hidden: expected comma-separated positive widths" in r.output
    assert r.exception is None or isinstance(r.exception, SystemExit)
    assert not (tmp_path / "run").exists()
