"""bench/train_speed.py runs end to end and compares like with like (no timing is asserted)."""

from __future__ import annotations

import importlib.util
import json
import sys

import pytest

from tests.support import ROOT


def _bench():
    spec = importlib.util.spec_from_file_location("train_speed", ROOT / "bench" / "train_speed.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _main(monkeypatch, *args: str) -> None:
    monkeypatch.setattr(sys, "argv", ["train_speed.py", *args])
    _bench().main()


def test_the_bench_prints_the_paired_ratios_and_their_interval(monkeypatch, capsys):
    _main(monkeypatch, "--steps", "240", "--segment", "120", "--repeat", "2", "--learning-starts", "120", "--clock", "cpu",
          "--timed-updates", "5", "--warmup", "160")
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["warmup"] == 160
    assert len(out["ratios_per_repeat"]) == len(out["ratios_plain_per_repeat"]) == 2
    low, high = out["ratio_ci95"]
    assert 0 < low <= out["ratio_geomean_of_repeats"] <= high
    assert out["ours_sps"] > 0 and out["sb3_sps"] > 0 and out["ms_per_update"] > 0


def test_a_bad_segment_is_refused(monkeypatch, capsys):
    with pytest.raises(SystemExit) as stop:
        _main(monkeypatch, "--segment", "6")
    assert stop.value.code == 2 and "multiples of 4" in capsys.readouterr().err


def test_a_bad_warmup_is_refused(monkeypatch, capsys):
    with pytest.raises(SystemExit) as stop:
        _main(monkeypatch, "--warmup", "10")
    assert stop.value.code == 2 and "--warmup" in capsys.readouterr().err


def test_our_trainer_and_sb3_reset_into_the_same_worlds():
    """Each env of either trainer gets the same world keys, in turns of any length."""
    bench = _bench()
    ours, sb3 = bench.Ours(400, 4, 200, True), bench.SB3(400, 4, 200)
    for _ in range(2):
        ours.advance(200)
        sb3.advance(200)
    a, b = ours.worlds.keys, sb3.worlds.keys
    assert sorted(a) == sorted(b) == [0, 1, 2, 3]
    for env in a:
        n = min(len(a[env]), len(b[env]))
        assert n >= 1 and a[env][:n] == b[env][:n]
    # and each env is in the world of its latest key
    envs = [s.env.unwrapped for s in ours.trainer.slots] + [e.unwrapped for e in sb3.model.env.envs]
    for e, keys in zip(envs, [a] * 4 + [b] * 4):
        assert e._world_key == keys[e._bench_index][-1]
    assert ours.trainer.step == sb3.model.num_timesteps == 400
