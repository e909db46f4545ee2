"""The collector-sim command line: outputs, reproducibility and bad input."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import matplotlib.image
import pytest
import yaml
from typer.testing import CliRunner

from simulator.app.cli import app
from simulator.scenario import Scenario, load_scenario

ROOT = Path(__file__).resolve().parent.parent
BAD = sorted((Path(__file__).parent / "data" / "bad_scenarios").glob("*.yaml"))
REQUIRED_KEYS = {
    "data_generated_bits", "data_collected_bits", "data_dropped_bits", "data_buffered_bits",
    "collection_ratio", "energy_used_j", "bits_per_joule", "latency_mean_s", "latency_p95_s",
    "recharges", "distance_m", "depleted", "total_reward", "slots", "relays",
}
runner = CliRunner()


def short_copy(tmp_path: Path, name: str = "diurnal", hours: float = 2.0) -> Path:
    data = yaml.safe_load((ROOT / "scenarios" / f"{name}.yaml").read_text())
    data["horizon_s"] = hours * 3600
    out = tmp_path / f"{name}-short.yaml"
    out.write_text(yaml.safe_dump(data))
    return out


def test_run_writes_every_output(tmp_path):
    scen = short_copy(tmp_path)
    out = tmp_path / "out"
    res = runner.invoke(app, ["run", str(scen), "--planner", "tsp", "--seed", "4", "--out", str(out)])
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())
    assert REQUIRED_KEYS <= set(m)
    assert m["seed"] == 4
    assert m["data_generated_bits"] == m["data_collected_bits"] + m["data_dropped_bits"] + m["data_buffered_bits"]
    with open(out / "trace.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == m["slots"] + sum(1 for r in rows if r["action"] == "recharge")
    assert {"time_s", "x", "y", "action", "energy_j", "bits", "reward"} <= set(rows[0])
    assert sum(int(r["bits"]) for r in rows) == m["data_collected_bits"]
    for png in ("trajectory.png", "timeline.png"):
        img = matplotlib.image.imread(out / png)
        assert img.shape[0] > 200 and img.shape[1] > 200
    assert load_scenario(scen).with_seed(4) == Scenario.model_validate_json((out / "scenario.json").read_text())
    page = (out / "replay.html").read_text()
    assert page.startswith("<!DOCTYPE html>") and "http://" not in page and "https://" not in page  # self-contained
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary files left


def test_same_seed_gives_byte_identical_metrics(tmp_path):
    scen = short_copy(tmp_path, "migration")
    outs = []
    for i, seed in enumerate([5, 5, 6]):
        out = tmp_path / f"o{i}"
        res = runner.invoke(app, ["run", str(scen), "-p", "greedy", "-s", str(seed), "-o", str(out), "--no-plots", "-q"])
        assert res.exit_code == 0, res.output
        outs.append((out / "metrics.json").read_bytes())
    assert outs[0] == outs[1]
    assert outs[0] != outs[2]


def test_default_output_folder_is_named_after_scenario_planner_and_seed(tmp_path, monkeypatch):
    scen = short_copy(tmp_path, hours=0.5)
    monkeypatch.chdir(tmp_path)
    res = runner.invoke(app, ["run", str(scen), "-p", "greedy", "--no-plots", "-q"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "runs" / "diurnal-greedy-1" / "metrics.json").is_file()


@pytest.mark.parametrize("path", BAD, ids=lambda p: p.stem)
def test_malformed_scenarios_exit_2_naming_the_field(path):
    expect = path.read_text().splitlines()[0].removeprefix("# expect:").strip()
    for command in (["validate", str(path)], ["run", str(path), "--no-plots", "-q"]):
        res = runner.invoke(app, command)
        assert res.exit_code == 2, res.output
        assert expect in res.output
        assert str(path) in res.output
        assert "Traceback" not in res.output
        assert not isinstance(res.exception, Exception) or isinstance(res.exception, SystemExit)


def test_there_are_at_least_ten_kinds_of_mistake():
    assert len(BAD) >= 10


@pytest.mark.parametrize(
    "args, expect",
    [
        (["run", "no/such/file.yaml"], "no such scenario file"),
        (["run", "scenarios/diurnal.yaml", "--planner", "warp-drive"], "--planner"),
        (["validate", "README.md"], "README.md"),
        # found by a review: the first two ended in a TypeError traceback, the others allocated
        # without bound (a MemoryError or a hang) or took any seed
        (["run", "scenarios/paper.yaml", "--planner", "collections:OrderedDict"], "not a planners.base.Planner"),
        (["run", "scenarios/paper.yaml", "--planner", "greedy@README.md"], "does not take a model"),
        (["compare", "scenarios/paper.yaml", "-p", "greedy", "--seeds", "100000000", "--out", "{tmp}/sweep"], "--seeds"),
        # found by a review: accepted, then "over the budget of 0"
        (["validate", "scenarios/paper.yaml", "--max-slots", "0.5"], "--max-slots: must be a finite number of at least 1"),
    ],
)
def test_other_bad_input_exits_2(args, expect, tmp_path):
    res = runner.invoke(app, [a.replace("{tmp}", str(tmp_path)) for a in args])
    assert res.exit_code == 2
    assert expect in res.output
    assert "Traceback" not in res.output


def test_unwritable_output_folder_exits_2(tmp_path):
    scen = short_copy(tmp_path, hours=0.2)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    res = runner.invoke(app, ["run", str(scen), "-o", str(blocker / "sub"), "--no-plots", "-q"])
    assert res.exit_code == 2
    assert "--out" in res.output


def test_schema_is_the_scenario_json_schema():
    res = runner.invoke(app, ["schema"])
    assert res.exit_code == 0
    schema = json.loads(res.output)
    assert schema == Scenario.model_json_schema()
    assert {"grid", "clusters", "mobile", "reward"} <= set(schema["properties"])


def test_console_script_runs_the_headline_scenario_and_fails_cleanly(tmp_path):
    exe = shutil.which("collector-sim", path=os.path.dirname(sys.executable))
    assert exe, "the collector-sim console script is installed beside the interpreter"
    ok = subprocess.run([exe, "run", str(ROOT / "scenarios/diurnal.yaml"), "-o", str(tmp_path / "d")],
                        capture_output=True, text=True, timeout=300)
    assert ok.returncode == 0, ok.stderr
    assert "collection ratio" in ok.stdout
    assert (tmp_path / "d" / "trajectory.png").is_file()
    bad = subprocess.run([exe, "run", str(BAD[0])], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2
    assert "Traceback" not in bad.stderr + bad.stdout


def test_validate_prints_the_work_estimate_and_run_honours_the_budget(tmp_path):
    ok = runner.invoke(app, ["validate", "scenarios/large.yaml"])
    assert ok.exit_code == 0, ok.output
    assert "4.32e+05 packets" in " ".join(ok.output.split())  # 1000 nodes x 0.005/s x 86,400 s
    res = runner.invoke(app, ["run", "scenarios/large.yaml", "-p", "greedy", "--max-packets", "1000", "-q", "-o", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert "--max-packets" in res.output and "clusters[0].traffic" in res.output
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("option,value", [("--eval-seeds", "-1"), ("--eval-seeds", "99999999999999999999999"),
                                          ("--hidden", "100000,100000")])
def test_train_options_beyond_their_bounds_exit_2(tmp_path, option, value):
    res = runner.invoke(app, ["train", "-p", "dqn-target", "--steps", "10", option, value, "--out", str(tmp_path / "run")])
    assert res.exit_code == 2 and option in res.output and "Traceback" not in res.output, res.output
    assert not (tmp_path / "run" / "latest.json").exists()


def test_a_replay_memory_beyond_its_byte_budget_exits_2(tmp_path):
    res = runner.invoke(app, ["train", "-p", "dqn-target", "--steps", "10", "--memory", "100000000000",
                              "--out", str(tmp_path / "run")])
    assert res.exit_code == 2 and "--memory" in res.output and "GiB" in res.output
    assert "Traceback" not in res.output


@pytest.mark.parametrize("command", [["validate"], ["compare", "-p", "greedy", "--seeds", "1"], ["train", "--steps", "10"]])
def test_a_scenario_over_the_slot_budget_names_the_commands_that_raise_it(tmp_path, command):
    """Found by a review: compare and train said "--max-slots raises it", an option they lack."""
    data = yaml.safe_load((ROOT / "scenarios" / "paper.yaml").read_text())
    data["grid"]["cell_m"], data["horizon_s"] = 0.1, 200_000  # 0.2 s slots: 1e6 of them
    path = tmp_path / "many-slots.yaml"
    path.write_text(yaml.safe_dump(data))
    cmd, *rest = command
    args = [cmd, *rest, str(path)]
    res = runner.invoke(app, [*args, "--out", str(tmp_path / "o")] if cmd != "validate" else args)
    text = " ".join(res.output.split())
    assert res.exit_code == 2 and "horizon_s:" in text and "run, validate and replay take --max-slots" in text, res.output


def test_a_long_check_message_is_printed_whole(tmp_path):
    """Found by a review: the check's advice was cut after 200 characters ("...or al...")."""
    path = tmp_path / "small-battery.yaml"
    path.write_text((ROOT / "scenarios" / "paper.yaml").read_text().replace("battery_j: 50_000", "battery_j: 1399"))
    res = runner.invoke(app, ["validate", str(path)])
    text = " ".join(res.output.split())
    assert res.exit_code == 2 and "battery_j" in text and "allow hover" in text and "..." not in text, res.output


def test_a_huge_key_in_a_scenario_is_cut_in_the_error(tmp_path):
    path = tmp_path / "longkey.yaml"
    path.write_text((ROOT / "scenarios" / "paper.yaml").read_text() + "? " + "k" * 200_000 + "\n: 1\n")
    res = runner.invoke(app, ["validate", str(path)])
    assert res.exit_code == 2 and "Extra inputs are not permitted" in res.output
    assert len(res.output) < 2000


def test_a_run_into_a_folder_of_another_run_leaves_none_of_its_files(tmp_path):
    """Found by a review: a --no-plots run into the folder of a run with plots kept the old pictures
    and replay beside the new metrics."""
    out = tmp_path / "out"
    out.mkdir()
    for name in ("trajectory.png", "timeline.png", "replay.html", "metrics.json"):
        (out / name).write_text("an earlier run's file")
    (out / "notes.txt").write_text("the user's own")
    res = runner.invoke(app, ["run", str(short_copy(tmp_path, "paper", 0.5)), "-p", "greedy", "--no-plots", "-q",
                              "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "notes.txt", "scenario.json", "trace.csv"]
    assert json.loads((out / "metrics.json").read_text())["scenario"] == "paper"


def test_a_run_whose_pictures_fail_leaves_no_picture_of_the_earlier_run(tmp_path, monkeypatch):
    """Found by a review: a run into an earlier run's folder that failed (or was interrupted) while
    drawing kept the earlier run's pictures beside its own new metrics."""
    import simulator.plots

    out = tmp_path / "out"
    scen = short_copy(tmp_path, "paper", 0.5)
    assert runner.invoke(app, ["run", str(scen), "-p", "tsp", "-q", "--out", str(out)]).exit_code == 0

    def broken(sim, path, title=None):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(simulator.plots, "plot_trajectory", broken)
    res = runner.invoke(app, ["run", str(scen), "-p", "greedy", "-q", "--out", str(out)])
    assert res.exit_code == 2 and "No space left on device" in res.output
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "scenario.json", "trace.csv"]
    ref = tmp_path / "ref"
    assert runner.invoke(app, ["run", str(scen), "-p", "greedy", "-q", "--no-plots", "--out", str(ref)]).exit_code == 0
    assert (out / "metrics.json").read_bytes() == (ref / "metrics.json").read_bytes()


@pytest.mark.parametrize("folder", ["p[/q]", "a:x:b", "c[red]d"])
def test_paths_are_printed_as_given(tmp_path, folder):
    """Found by a review: rich read '[/q]' in a path as markup (a MarkupError traceback) and ':x:'
    as an emoji code."""
    scen = tmp_path / folder / "s.yaml"
    scen.parent.mkdir(parents=True)
    shutil.copy(short_copy(tmp_path, "paper", 0.5), scen)
    res = runner.invoke(app, ["validate", str(scen)])
    assert res.exit_code == 0 and f"{scen}: ok" in "".join(res.output.split("\n")), res.output
    out = tmp_path / folder / "run"
    res = runner.invoke(app, ["run", str(scen), "-p", "greedy", "--no-plots", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert str(out / "metrics.json") in "".join(res.output.split("\n"))


def test_sigterm_and_a_full_stdout_end_the_console_script_without_traceback_or_temporary_file(tmp_path):
    exe = shutil.which("collector-sim", path=os.path.dirname(sys.executable))
    full = subprocess.run([exe, "schema"], stdout=open("/dev/full", "w"), stderr=subprocess.PIPE, text=True, timeout=120)
    assert full.returncode == 1 and full.stderr.strip() == "error: No space left on device", full.stderr
    out = tmp_path / "out"
    proc = subprocess.Popen([exe, "run", str(ROOT / "scenarios/diurnal.yaml"), "-p", "greedy", "-q", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (out / "metrics.json").exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)  # the pictures come last: the run is now writing them
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode in (0, 143) and "Traceback" not in err, err
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]


def test_a_sweep_whose_seeds_would_pass_the_largest_seed_names_the_file_and_seeds(tmp_path):
    path = tmp_path / "max-seed.yaml"
    text = (ROOT / "scenarios" / "paper.yaml").read_text()
    path.write_text(text.replace("\nseed: 1\n", f"\nseed: {2**63 - 1}\n"))
    res = runner.invoke(app, ["compare", str(path), "-p", "greedy", "--seeds", "2", "--out", str(tmp_path / "sweep")])
    assert res.exit_code == 2 and "max-seed.yaml" in res.output and "--seeds 2" in res.output, res.output
    assert runner.invoke(app, ["compare", str(path), "-p", "greedy", "--seeds", "1", "--out", str(tmp_path / "one"),
                               "-q"]).exit_code == 0


def test_worlds_into_the_folder_of_a_larger_family_leaves_only_the_new_one(tmp_path):
    """Found by a review: --count 1 after --count 2 kept the earlier test-001.yaml (another horizon)."""
    out = tmp_path / "w"
    assert runner.invoke(app, ["worlds", "test", "--count", "2", "--out", str(out)]).exit_code == 0
    (out / "notes.yaml").write_text("the user's own\n")
    (out / "test-005.yaml").write_text("# my own world, named like the family's\n")
    res = runner.invoke(app, ["worlds", "test", "--count", "1", "--horizon-h", "1", "--out", str(out)])
    assert res.exit_code == 0 and "removed 1" in res.output, res.output
    assert sorted(p.name for p in out.iterdir()) == ["notes.yaml", "test-000.yaml", "test-005.yaml"]
    assert load_scenario(out / "test-000.yaml").horizon_s == 3600


def test_the_summary_and_compare_messages_print_no_markup_tags_or_escapes(tmp_path):
    """With the consoles' markup off (a review's fix above), a message that relied on it would
    print its tags ("[red]yes[/]") and an escaped path its backslashes ("\\[x]")."""
    from rich.console import Console

    from simulator.app.cli import summary_table

    res = runner.invoke(app, ["run", str(short_copy(tmp_path, "paper", 0.5)), "-p", "greedy", "-q", "--no-plots",
                              "--out", str(tmp_path / "r")])
    assert res.exit_code == 0, res.output
    m = json.loads((tmp_path / "r" / "metrics.json").read_text())
    console = Console(markup=False, width=100, record=True)
    console.print(summary_table({**m, "depleted": True}, "t"))
    text = console.export_text()
    assert "yes" in text and "[red]" not in text
    out = tmp_path / "sweep[x]"
    res = runner.invoke(app, ["compare", str(short_copy(tmp_path, "paper", 0.5)), "-p", "greedy,nosuch", "--seeds", "1",
                              "--out", str(out)])
    assert "warning: planner(s) nosuch not available" in " ".join(res.output.split()), res.output
    assert "[yellow]" not in res.output and "\\[" not in res.output
    assert f"wrote {out}" in "".join(res.output.split("\n")), res.output
