"""Hostile scenario files: each is refused with exit 2 and one message naming the problem, fast
and in little memory, or runs and writes strict JSON (issue #10).

The corpus is tests/data/hostile/*.yaml (regenerate with its make_corpus.py); the first line of
each file says what the error must contain (``# expect: TEXT``) or ``# expect: ok``. Most cases
run in-process through typer's CliRunner; a handful run as real processes, which report their own
peak RSS (VmHWM of /proc/self/status at exit), to show nothing is allocated before the refusal.
(``ru_maxrss`` of the child is no measure: Linux carries the parent's high-water mark across
vfork and exec, so a child of a large pytest worker reports the worker's size.)
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from simulator.app.cli import app
from simulator.budget import DEFAULT_LIMITS, BudgetError, estimate, limits_with
from simulator.scenario import ScenarioError, load_scenario, parse_scenario
from simulator.scenario_limits import MAX_FILE_BYTES

ROOT = Path(__file__).resolve().parent.parent
HOSTILE = Path(__file__).parent / "data" / "hostile"
CORPUS = sorted(HOSTILE.glob("*.yaml"))
REFUSED = [p for p in CORPUS if not p.read_bytes().startswith(b"# expect: ok")]
RUNS = [p for p in CORPUS if p not in REFUSED]
# Run as real processes: the cases that used to eat gigabytes or print a 1,100-line traceback.
IN_A_PROCESS = ["nodes_1e9", "deep_flow_list", "billion_laughs"]
RSS_BUDGET_MB = 300  # the interpreter with the CLI imported is ~120 MB
PEAK_REPORTING_CLI = """\
import atexit, os, sys
def report_peak():
    with open("/proc/self/status") as f:
        kb = next(int(line.split()[1]) for line in f if line.startswith("VmHWM:"))
    with open(os.environ["PEAK_RSS_FILE"], "w") as out:
        out.write(str(kb))
atexit.register(report_peak)
sys.argv = ["collector-sim", *sys.argv[1:]]
from simulator.app.cli import main
main()
"""
runner = CliRunner()


def expectation(path: Path) -> str:
    return path.read_bytes().split(b"\n", 1)[0].decode().removeprefix("# expect:").strip()


def strict_json(text: str):
    def refuse(name: str):
        raise ValueError(f"not strict JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def assert_refused(res, expect: str, where: str) -> None:
    assert res.exit_code == 2, res.output
    assert expect in res.output, res.output
    assert where in res.output
    assert "Traceback" not in res.output
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)


def test_the_corpus_is_large_and_varied():
    assert len(CORPUS) >= 60
    assert len(REFUSED) >= 60 and len(RUNS) >= 5
    kinds = {p.stem.split("_")[0] for p in CORPUS}
    assert {"inf", "budget", "name", "dup", "deep", "ok"} <= kinds


IN_PROCESS_GROWTH_MB = 100  # a refusal allocates nothing of the size the file asks for


def status_mb(field: str) -> float:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith(field + ":")) / 1024


def reset_high_water() -> float:
    """Reset this process's peak RSS to its current RSS (Linux: 5 > /proc/self/clear_refs); return it."""
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")
    return status_mb("VmRSS")


@pytest.mark.parametrize("path", REFUSED, ids=lambda p: p.stem)
def test_hostile_file_exits_2_naming_the_problem(path, tmp_path):
    before = reset_high_water()
    res = runner.invoke(app, ["validate", str(path)])
    assert_refused(res, expectation(path), str(path))
    if path.stat().st_size < 20_000:  # run refuses it the same way (the big ones: see validate)
        out = tmp_path / "out"
        res = runner.invoke(app, ["run", str(path), "-p", "greedy", "--no-plots", "-q", "-o", str(out)])
        assert_refused(res, expectation(path), str(path))
        assert not out.exists()
    assert status_mb("VmHWM") - before < IN_PROCESS_GROWTH_MB  # the peak during this case


@pytest.mark.parametrize("path", RUNS, ids=lambda p: p.stem)
def test_unusual_but_valid_file_runs_and_writes_strict_json(path, tmp_path):
    assert runner.invoke(app, ["validate", str(path)]).exit_code == 0
    out = tmp_path / "out"
    res = runner.invoke(app, ["run", str(path), "-p", "greedy", "--no-plots", "-q", "-o", str(out)])
    assert res.exit_code == 0, res.output
    m = strict_json((out / "metrics.json").read_text())
    assert m["data_generated_bits"] == m["data_collected_bits"] + m["data_dropped_bits"] + m["data_buffered_bits"]
    assert all(math.isfinite(v) for v in m.values() if isinstance(v, float))


def test_hostile_files_in_a_real_process_exit_2_quickly_in_little_memory(tmp_path):
    procs = []
    for stem in IN_A_PROCESS:
        log = tempfile.TemporaryFile(dir=tmp_path)
        env = {**os.environ, "PEAK_RSS_FILE": str(tmp_path / f"{stem}.peak")}
        cmd = [sys.executable, "-c", PEAK_REPORTING_CLI, "run", str(HOSTILE / f"{stem}.yaml"), "-p", "greedy",
               "--no-plots", "-q", "-o", str(tmp_path / stem)]
        procs.append((stem, subprocess.Popen(cmd, stdout=log, stderr=log, env=env, cwd=ROOT), log))
    try:
        for stem, proc, log in procs:
            proc.wait(timeout=120)
            log.seek(0)
            output = log.read().decode()
            assert proc.returncode == 2, (stem, output)
            assert expectation(HOSTILE / f"{stem}.yaml") in output
            assert "Traceback" not in output and output.startswith("error:")
            peak_mb = int((tmp_path / f"{stem}.peak").read_text()) / 1024
            assert 30 < peak_mb < RSS_BUDGET_MB, (stem, peak_mb)  # above 30: the interpreter itself was measured
            assert not (tmp_path / stem).exists()
    finally:
        for _, proc, log in procs:
            if proc.returncode is None:
                proc.kill()
                proc.wait()
            log.close()


def test_a_file_over_the_size_limit_is_refused_before_parsing(tmp_path):
    big = tmp_path / "big.yaml"
    big.write_text("# padding\n" * (MAX_FILE_BYTES // 10 + 1))
    assert_refused(runner.invoke(app, ["validate", str(big)]), f"at most {MAX_FILE_BYTES:,} bytes", str(big))


def test_directory_fifo_and_device_get_their_own_message(tmp_path):
    fifo = tmp_path / "pipe.yaml"
    os.mkfifo(fifo)
    for path, what in ((tmp_path, "is a directory"), (fifo, "is a FIFO"), (Path("/dev/null"), "character device")):
        for command in ("validate", "run"):
            res = runner.invoke(app, [command, str(path)])
            assert_refused(res, what, str(path))
            assert "no such scenario file" not in res.output
    assert_refused(runner.invoke(app, ["validate", str(tmp_path / "nope.yaml")]), "no such scenario file", "nope.yaml")


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads any file")
def test_an_unreadable_file_says_permission_denied(tmp_path):
    f = tmp_path / "secret.yaml"
    f.write_text((HOSTILE / "ok_base.yaml").read_text())
    f.chmod(0)
    assert_refused(runner.invoke(app, ["validate", str(f)]), "permission denied", str(f))


@pytest.mark.parametrize("seed", ["-1", str(2**64), "-99999999999999999999"])
def test_seed_option_is_validated_like_the_files_seed(seed, tmp_path):
    res = runner.invoke(app, ["run", str(HOSTILE / "ok_base.yaml"), "-p", "greedy", "--seed", seed, "-q", "--no-plots", "-o", str(tmp_path / "o")])
    assert_refused(res, "--seed", "--seed")
    with pytest.raises(ScenarioError, match="seed"):
        load_scenario(HOSTILE / "ok_base.yaml").with_seed(int(seed))


def test_seed_option_at_the_top_of_the_range_runs(tmp_path):
    top = str(2**63 - 1)
    res = runner.invoke(app, ["run", str(HOSTILE / "ok_base.yaml"), "-p", "greedy", "--seed", top, "-q", "--no-plots", "-o", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    assert strict_json((tmp_path / "o" / "metrics.json").read_text())["seed"] == 2**63 - 1


@pytest.mark.parametrize("value", ["0", "-5", "nan", "inf"])
def test_budget_options_must_be_positive_and_finite(value):
    for flag in ("--max-packets", "--max-slots"):
        assert_refused(runner.invoke(app, ["validate", str(HOSTILE / "ok_base.yaml"), flag, value]), flag, flag)


def test_the_budget_can_be_raised_deliberately():
    path = HOSTILE / "budget_packets.yaml"
    refused = runner.invoke(app, ["validate", str(path)])
    assert_refused(refused, "--max-packets", str(path))
    assert "8.64e+10 packets" in refused.output  # the estimate: 100,000 nodes x 10/s x 86,400 s
    ok = runner.invoke(app, ["validate", str(path), "--max-packets", "1e11"])
    assert ok.exit_code == 0, ok.output
    assert "8.64e+10 packets" in " ".join(ok.output.split())
    slots = HOSTILE / "budget_slots.yaml"
    assert_refused(runner.invoke(app, ["validate", str(slots)]), "--max-slots", str(slots))
    assert runner.invoke(app, ["validate", str(slots), "--max-slots", "1e8"]).exit_code == 0


def test_budget_error_from_python_names_every_field_over_the_limit():
    data = parse_scenario_data("budget_packets")
    with pytest.raises(BudgetError) as err:
        parse_scenario(data, "budget_packets")
    assert "clusters[0].traffic" in str(err.value)
    assert err.value.work.draws == pytest.approx(100_000 * 10 * 86400)
    assert parse_scenario(data, "x", limits=None).clusters[0].nodes == 100_000  # the budget is optional
    assert parse_scenario(data, "x", limits=limits_with(max_packets=1e11)).horizon_s == 86400


def parse_scenario_data(stem: str) -> dict:
    import yaml

    return yaml.safe_load((HOSTILE / f"{stem}.yaml").read_text())


def test_default_output_folder_stays_under_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = runner.invoke(app, ["run", str(HOSTILE / "ok_base.yaml"), "-p", "greedy", "--no-plots", "-q"])
    assert res.exit_code == 0, res.output
    assert [p.name for p in (tmp_path / "runs").iterdir()] == ["hostile-greedy-1"]


def test_shipped_scenarios_and_training_worlds_are_within_the_limits():
    from planners.dqn.worlds import random_world

    for path in sorted((ROOT / "scenarios").glob("*.yaml")):
        w = estimate(load_scenario(path))
        assert w.draws < DEFAULT_LIMITS.max_packets / 2, path  # city.yaml: 0.39 of it
        assert w.nodes <= DEFAULT_LIMITS.max_nodes and w.held < DEFAULT_LIMITS.max_held_packets / 2, path
    for seed in range(200):
        random_world(np.random.default_rng(seed))  # parse_scenario checks bounds and budget
