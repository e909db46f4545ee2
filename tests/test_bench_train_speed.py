"""bench/train_speed.py runs end to end and compares like with like (no timing is asserted)."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys

from tests.support import ROOT


def _bench():
    spec = importlib.util.spec_from_file_location("train_speed", ROOT / "bench" / "train_speed.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_bench_prints_the_paired_ratios_and_their_interval():
    run = subprocess.run([sys.executable, "bench/train_speed.py", "--steps", "400", "--segment", "200", "--repeat", "2",
                          "--learning-starts", "200", "--clock", "cpu"],
                         cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout.strip().splitlines()[-1])
    assert len(out["ratios_per_repeat"]) == len(out["ratios_plain_per_repeat"]) == 2
    low, high = out["ratio_ci95"]
    assert 0 < low <= out["ratio_geomean_of_repeats"] <= high
    assert out["ours_sps"] > 0 and out["sb3_sps"] > 0 and out["ms_per_update"] > 0


def test_a_bad_segment_is_refused():
    run = subprocess.run([sys.executable, "bench/train_speed.py", "--segment", "6"], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 2 and "multiples of 4" in run.stderr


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
    assert ours.trainer.step == sb3.model.num_timesteps == 400
