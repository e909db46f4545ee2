"""bench/slot_instructions.py counts a short greedy episode and a bare SimPy loop under callgrind
and prints their instructions and ratio (nothing about their size is asserted but that they are
counted)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from tests.support import ROOT

BENCH = ROOT / "bench" / "slot_instructions.py"


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind is not installed")
def test_the_bench_counts_a_slot_and_a_bare_timeout():
    done = subprocess.run([sys.executable, str(BENCH), "--hours", "0.25", "--bare-events", "2000"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["slots"] > 50
    assert out["instructions_per_slot"] > out["instructions_per_bare_event"] > 0
    assert out["slot_cost_in_bare_instructions"] == pytest.approx(
        out["instructions_per_slot"] / out["instructions_per_bare_event"], rel=1e-3)


def test_bad_arguments_are_refused():
    done = subprocess.run([sys.executable, str(BENCH), "--hours", "0"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "--hours" in done.stderr and "Traceback" not in done.stderr
