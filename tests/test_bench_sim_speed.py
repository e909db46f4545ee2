"""bench/sim_speed.py runs end to end and pairs each repeat's bare SimPy run with its model run
(no timing is asserted)."""

from __future__ import annotations

import importlib.util
import json
import sys

import pytest

from tests.support import ROOT


def _main(monkeypatch, *args: str) -> None:
    spec = importlib.util.spec_from_file_location("sim_speed", ROOT / "bench" / "sim_speed.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    monkeypatch.setattr(sys, "argv", ["sim_speed.py", *args])
    module.main()


def test_the_bench_prints_each_repeats_cost_and_their_interval(monkeypatch, capsys):
    _main(monkeypatch, "--repeat", "2", "--bare-events", "20000")
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    costs = out["slot_cost_per_repeat"]
    assert len(costs) == 2 and all(c > 0 for c in costs)
    low, high = out["slot_cost_ci95"]
    assert low <= out["slot_cost_in_bare_events"] <= high
    assert min(costs) - 0.01 <= out["slot_cost_in_bare_events"] <= max(costs) + 0.01
    assert out["slot_cost_best_of_each"] == pytest.approx(out["bare_simpy_events_per_s"] / out["slots_per_s"], rel=1e-3)
    assert out["large_day_wall_s"] > 0


def test_bad_arguments_are_refused(monkeypatch, capsys):
    with pytest.raises(SystemExit) as stop:
        _main(monkeypatch, "--repeat", "0")
    assert stop.value.code == 2 and "--repeat" in capsys.readouterr().err
