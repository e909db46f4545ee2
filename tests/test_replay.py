"""replay.html: built from a run folder, checked in Python and in a real headless Chromium.

The browser test loads the page from a file URL with ``?selftest=play``: the page plays the whole
episode through its own playback loop (driven by a fake clock), scrubs the slider to the last
frame and writes a JSON verdict into ``<pre id="selftest">`` (frames, JavaScript errors caught by
window.onerror / console.error, the counters it then shows). A screenshot is kept in the test's
tmp folder (its path is printed; run with ``-s`` to see it).
"""

from __future__ import annotations

import csv
import html
import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from planners.registry import make_planner
from simulator import atomic
from simulator.app.replay_cli import replay
from simulator.episode import run_episode
from simulator.outputs import write_episode
from simulator.replay import ReplayError, max_frames_for, select_rows, write_replay
from simulator.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
CHROMIUM = Path("/usr/bin/chromium")
FIVE_MB = 5 * 1024 * 1024
DATA = re.compile(r'<script id="replay-data" type="application/json">(.*?)</script>', re.S)
SELFTEST = re.compile(r'<pre id="selftest">(.*?)</pre>', re.S)

_app = typer.Typer()
_app.command()(replay)
_app.command("noop", hidden=True)(lambda: None)  # two commands: typer keeps `replay` as a subcommand


def replay_cli(*args):
    return CliRunner().invoke(_app, ["replay", *map(str, args)])


@pytest.fixture(scope="module")
def day(tmp_path_factory):
    """A whole diurnal day with the greedy planner: the run folder as `collector-sim run` writes it."""
    scenario = load_scenario(ROOT / "scenarios" / "diurnal.yaml")
    sim, metrics = run_episode(scenario, make_planner("greedy"))
    out = tmp_path_factory.mktemp("run") / "diurnal-greedy-1"
    write_episode(sim, metrics, out, plots=False)
    return out, scenario, sim, metrics


def page_data(path: Path) -> dict:
    return json.loads(DATA.search(path.read_text(encoding="utf-8")).group(1))


def test_replay_command_rebuilds_the_page_from_the_run_folder(day, tmp_path):
    run_dir, _, _, metrics = day
    page = tmp_path / "replay.html"
    result = replay_cli(run_dir, "--scenario", ROOT / "scenarios" / "diurnal.yaml", "--out", page)
    assert result.exit_code == 0, result.output
    text = page.read_text(encoding="utf-8")
    assert page.stat().st_size <= FIVE_MB
    assert not re.search(r'\b(src|href)\s*=|https?://|@import|url\(', text), "the page must load nothing from elsewhere"
    data = page_data(page)
    rows = sum(1 for _ in open(run_dir / "trace.csv")) - 1
    assert data["decimation"] == {"rows": rows, "frames": rows + 2, "stride": 1, "max_frames": max_frames_for(6)}
    assert len(data["t"]) == len(data["e"]) == len(data["fill"][0]) == rows + 2 and len(data["path"]["steps"]) == rows
    assert sum(data["collected"]) == metrics["data_collected_bits"]
    assert sum(data["dropped"]) == metrics["data_dropped_bits"]
    assert data["buffered"][-1] == metrics["data_buffered_bits"]
    assert sum(data["recharges"]) == metrics["recharges"]
    assert data["t"][-1] == metrics["end_time_s"]
    with open(run_dir / "trace.csv") as f:  # the planner's targets, as the trace records them
        want = [[i + 1, int(r["target_x"]), int(r["target_y"])] for i, r in enumerate(csv.DictReader(f))
                if r["target_x"] != "-1"]
    assert want and data["target"] == want
    x, y, cells = *data["start"], []
    for step in data["path"]["steps"]:  # the undecimated path decodes to the trace's cells
        code = "abcdefghi".index(step)
        x, y = x + code // 3 - 1, y + code % 3 - 1
        cells.append([x, y])
    with open(run_dir / "trace.csv") as f:
        trace = list(csv.DictReader(f))
    assert cells == [[int(r["x"]), int(r["y"])] for r in trace]
    timed = {row: t for row, t in data["path"]["times"]}  # rows not one slot after the previous: recharges
    assert {i for i, r in enumerate(trace, start=1) if r["action"] == "recharge"} == set(timed)
    assert all(timed[i] == float(trace[i - 1]["time_s"]) for i in timed)


def test_the_page_from_the_episode_in_memory_equals_the_page_from_its_files(day, tmp_path):
    run_dir, scenario, sim, _ = day
    atomic.write_text(run_dir / "scenario.json", scenario.model_dump_json(indent=2))  # what the run hook writes
    from_files = page_data(write_replay(run_dir, out=tmp_path / "files.html"))  # the scenario from scenario.json
    from_sim = page_data(write_replay(run_dir, sim=sim, out=tmp_path / "sim.html"))
    assert from_sim["warnings"] == from_files["warnings"] == []
    exact_only = ("fill", "buffered", "e")  # trace.csv rounds times to the ms and energies to the mJ
    assert {k: v for k, v in from_files.items() if k not in exact_only} == {k: v for k, v in from_sim.items() if k not in exact_only}
    assert from_files["buffered"][-1] == from_sim["buffered"][-1]
    values = [(a, b) for k in range(len(from_sim["fill"])) for a, b in zip(from_files["fill"][k], from_sim["fill"][k])]
    assert sum(a != b for a, b in values) <= len(values) // 1000  # an arrival within a ms of a row, now and then
    assert max(abs(a - b) for a, b in zip(from_files["e"], from_sim["e"])) <= 1


def test_the_rebuilt_buffers_are_the_episodes_own(day):
    """Per-relay buffers come from a fresh relay bank fed the same traffic: equal to the model's."""
    run_dir, scenario, sim, _ = day
    page = write_replay(run_dir, sim=sim)
    data = page_data(page)
    cap = [r["capacity_bits"] for r in data["relays"]]
    kinds = [row[3] for row in csv.reader(open(run_dir / "trace.csv"))][1:]
    for f, (kind, held) in enumerate(zip(kinds, sim.trace.buffered), start=1):
        if kind != "recharge":  # the model records a recharge row without bringing the relays up to date
            assert [data["fill"][k][f] for k in range(len(cap))] == [round(1000 * b / c) for b, c in zip(held, cap)]
            assert data["buffered"][f] == sum(held)


def test_decimation_keeps_recharges_the_end_and_exact_counters(day, tmp_path):
    run_dir, scenario, _, metrics = day
    actions = [row[3] for row in csv.reader(open(run_dir / "trace.csv"))][1:]
    rows, stride = select_rows(actions, 1000)
    assert len(rows) <= 1000 and stride > 1 and rows[-1] == len(actions) - 1
    assert all(i in rows and i - 1 in rows for i, a in enumerate(actions) if a == "recharge")
    data = page_data(write_replay(run_dir, scenario, out=tmp_path / "small.html", max_frames=1000))
    assert data["decimation"]["stride"] == stride and len(data["t"]) == len(rows) + 2
    assert sum(data["collected"]) == metrics["data_collected_bits"] and data["buffered"][-1] == metrics["data_buffered_bits"]
    assert max_frames_for(6) == 20_000 and max_frames_for(400) < 20_000


def test_bad_run_folders_get_a_clear_error(day, tmp_path):
    run_dir, scenario, _, _ = day
    bare = tmp_path / "bare"
    bare.mkdir()
    for name in ("metrics.json", "trace.csv"):
        (bare / name).write_bytes((run_dir / name).read_bytes())
    result = replay_cli(bare)
    assert result.exit_code == 2 and "no scenario.json" in result.output and "--scenario" in result.output
    result = replay_cli(tmp_path / "missing")
    assert result.exit_code == 2 and "not a run folder" in result.output
    lines = (bare / "trace.csv").read_text().splitlines()
    i = next(n for n, line in enumerate(lines) if n and line.split(",")[6] != "0")
    cols = lines[i].split(",")
    cols[6] = str(int(cols[6]) * 50)
    lines[i] = ",".join(cols)
    (bare / "trace.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(ReplayError, match="another world"):
        write_replay(bare, scenario)
    other = scenario.model_copy(update={"name": "other"})
    with pytest.raises(ReplayError, match="not 'other'"):
        write_replay(run_dir, other)
    wider = scenario.model_copy(update={"grid": scenario.grid.model_copy(update={"size": scenario.grid.size + 1})})
    with pytest.raises(ReplayError, match="grid.size .* not the run's scenario"):  # a page on the wrong grid, before
        write_replay(run_dir, wider)


def chromium(tmp_path: Path, url: str, *extra: str, timeout: float = 120) -> tuple[str, float]:
    """Run headless Chromium once; it is stopped by its own pid (its process group) if it hangs."""
    cmd = [str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           "--disable-extensions", "--mute-audio", f"--user-data-dir={tmp_path / 'chromium-profile'}",
           "--virtual-time-budget=10000", *extra, url]
    start = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return out, time.monotonic() - start


@pytest.mark.skipif(not CHROMIUM.exists(), reason="needs Debian's chromium at /usr/bin/chromium (apt-get install chromium)")
def test_the_page_plays_a_whole_day_in_chromium_and_ends_on_the_metrics(day, tmp_path):
    run_dir, scenario, sim, metrics = day
    page = write_replay(run_dir, scenario, sim=sim, out=tmp_path / "replay.html")
    assert page.stat().st_size <= FIVE_MB
    dom, seconds = chromium(tmp_path, page.as_uri() + "?selftest=play", "--dump-dom")
    found = SELFTEST.search(dom)
    assert found, f"no self-check in the page's DOM:\n{dom[:2000]}"
    check = json.loads(html.unescape(found.group(1)))
    rows = len(sim.trace)
    assert check["errors"] == [] and check["ok"] is True
    assert check["frames"] == rows + 2 and check["rows"] == rows
    assert check["played"]["reached_s"] == metrics["end_time_s"] and check["played"]["draws"] > 100
    final = check["final"]
    assert final["frame"] == rows + 1 and final["time_s"] == metrics["end_time_s"]
    assert final["collected_bits"] == metrics["data_collected_bits"]
    assert final["dropped_bits"] == metrics["data_dropped_bits"]
    assert final["buffered_bits"] == metrics["data_buffered_bits"]
    assert final["generated_bits"] == metrics["data_generated_bits"]
    assert final["recharges"] == metrics["recharges"]
    assert final["energy_j"] == round(metrics["final_energy_j"])
    assert final["path_rows"] == rows and final["cell"] == [sim.trace.x[-1], sim.trace.y[-1]]
    shot = tmp_path / "replay-noon.png"
    _, shot_seconds = chromium(tmp_path, page.as_uri() + "?t=43200", f"--screenshot={shot}", "--window-size=1200,900")
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    print(f"\nchromium: self-check {seconds:.1f} s ({check['played']}), screenshot {shot_seconds:.1f} s: {shot}")


def test_trajectory_figures_label_the_grid_and_keep_the_markers_on_top(day, tmp_path):
    import matplotlib.image
    import matplotlib.pyplot as plt

    from simulator.plots import draw_trajectory, plot_trajectory, windows

    _, scenario, sim, _ = day
    assert windows(86400.0) == [(0.0, 21600.0), (21600.0, 43200.0), (43200.0, 64800.0), (64800.0, 86400.0)]
    assert windows(3600.0) == [(0.0, 3600.0)] and len(windows(7 * 86400.0)) == 4
    fig, ax = plt.subplots()
    draw_trajectory(ax, sim, "t")
    assert ax.get_xlabel().startswith("x (cell") and ax.get_ylabel().startswith("y (cell")
    for ticks in (ax.get_xticks(), ax.get_yticks()):
        inside = [t for t in ticks if -0.5 <= t <= scenario.grid.size - 0.5]
        assert inside == list(range(scenario.grid.size))  # one integer tick per cell
    z = {tuple(c.get_offsets()[0]) if len(c.get_offsets()) == 1 else "many": c.get_zorder() for c in ax.collections
         if hasattr(c, "get_offsets") and c.get_offsets().size}
    safe_z = max(c.get_zorder() for c in ax.collections if len(c.get_offsets()) == len(scenario.safe_spots))
    start = tuple(map(float, scenario.mobile.start))
    assert z[start] > safe_z  # the start star is drawn above the safe spot it sits on
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "start" in labels and "end" in labels and any("size = data collected" in t for t in labels)
    assert sum(t.endswith("Mbit") for t in labels) == 3
    plt.close(fig)
    out = tmp_path / "trajectory.png"
    plot_trajectory(sim, out)  # a day: four 6 h panels
    assert matplotlib.image.imread(out).shape[1] > 1000


@pytest.mark.skipif(not CHROMIUM.exists(), reason="needs Debian's chromium at /usr/bin/chromium (apt-get install chromium)")
def test_a_decimated_page_with_planner_targets_plays_without_errors(day, tmp_path):
    """Target columns, when a trace has them, are drawn; a decimated page still ends on the metrics."""
    run_dir, scenario, sim, metrics = day
    run = tmp_path / "run"
    run.mkdir()
    (run / "metrics.json").write_bytes((run_dir / "metrics.json").read_bytes())
    rows = list(csv.reader(open(run_dir / "trace.csv")))
    cells = [r["cell"] for r in metrics["relays"]]
    with open(run / "trace.csv", "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow([*rows[0], "target_x", "target_y"])
        for i, row in enumerate(rows[1:]):
            target = cells[(i // 50) % len(cells)] if i % 7 else ["", ""]
            w.writerow([*row, *target])
    page = write_replay(run, scenario, max_frames=1500)
    data = page_data(page)
    assert data["decimation"]["stride"] > 1 and len(data["t"]) <= 1502 and len(data["target"]) > 1000
    dom, _ = chromium(tmp_path, page.as_uri() + "?selftest=play", "--dump-dom")
    check = json.loads(html.unescape(SELFTEST.search(dom).group(1)))
    assert check["errors"] == [] and check["frames"] == len(data["t"])
    assert check["final"]["collected_bits"] == metrics["data_collected_bits"]
    assert check["final"]["buffered_bits"] == metrics["data_buffered_bits"]
    assert check["final"]["recharges"] == metrics["recharges"]


def test_overflow_is_rebuilt_per_relay_and_flagged_per_frame(tmp_path):
    """Small buffers and a planner that dawdles: drops happen, the page counts them like the model."""
    import yaml

    data = yaml.safe_load((ROOT / "scenarios" / "diurnal.yaml").read_text())
    data.update(horizon_s=3 * 3600.0, relays={"buffer_bits": 40_000})
    scenario = load_scenario(_write(tmp_path / "small-buffers.yaml", yaml.safe_dump(data)))
    sim, metrics = run_episode(scenario, make_planner("random"))
    run_dir = tmp_path / "run"
    write_episode(sim, metrics, run_dir, plots=False)
    assert metrics["data_dropped_bits"] > 0
    for page in (write_replay(run_dir, sim=sim, out=tmp_path / "a.html"), write_replay(run_dir, scenario, out=tmp_path / "b.html")):
        d = page_data(page)
        assert sum(d["dropped"]) == metrics["data_dropped_bits"] and d["warnings"] == []
        assert {k for _, k in d["overflow"]} == {r["id"] for r in metrics["relays"] if r["dropped_bits"]}
        assert all(d["dropped"][f] > 0 for f, _ in d["overflow"])
        pkt = sim.plan.relays[0].packet_bits
        assert max(max(fill) for fill in d["fill"]) == round(1000 * (40_000 // pkt * pkt) / 40_000)  # full: drawn full
    if CHROMIUM.exists():  # the flashing frames drawn in a real browser, without errors
        dom, _ = chromium(tmp_path, page.as_uri() + "?selftest=play", "--dump-dom")
        check = json.loads(html.unescape(SELFTEST.search(dom).group(1)))
        assert check["errors"] == [] and check["final"]["dropped_bits"] == metrics["data_dropped_bits"]


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _edited_copy(run_dir: Path, dest: Path, metrics=None, trace_row=None) -> Path:
    import shutil

    shutil.copytree(run_dir, dest)
    if metrics is not None:
        m = json.loads((dest / "metrics.json").read_text())
        m.update(metrics)
        (dest / "metrics.json").write_text(json.dumps(m))
    if trace_row is not None:
        lines = (dest / "trace.csv").read_text().splitlines()
        cols = lines[1].split(",")
        for i, value in trace_row.items():
            cols[i] = value
        lines[1] = ",".join(cols)
        (dest / "trace.csv").write_text("\n".join(lines) + "\n")
    return dest


@pytest.mark.parametrize("metrics,trace_row", [
    ({"end_time_s": float("nan")}, None), ({"end_time_s": "abc"}, None), ({"relays": 5}, None),
    ({"relays": ["x"]}, None), (None, {5: "inf"}), (None, {0: "nan"}),
    (None, {3: "x" * 200_000}),  # over csv's field size limit: csv.Error
])
def test_a_run_folder_edited_by_hand_gets_an_error_not_a_traceback(day, tmp_path, metrics, trace_row):
    """Found by a review: each of these ended in a traceback (ValueError, TypeError, AttributeError,
    OverflowError)."""
    run_dir, *_ = day
    edited = _edited_copy(run_dir, tmp_path / "edited", metrics, trace_row)
    result = replay_cli(edited, "--out", tmp_path / "page.html")
    assert result.exit_code == 2 and "Traceback" not in result.output, result.output
    assert "edited" in result.output and not (tmp_path / "page.html").exists()


def test_the_scenario_of_a_run_folder_is_held_to_the_work_budget(day, tmp_path):
    """replay regenerates the run's traffic from scenario.json: an edited file used to be read
    without the budget (10^8 nodes ran out of memory)."""
    run_dir, *_ = day
    edited = _edited_copy(run_dir, tmp_path / "edited")
    s = json.loads((edited / "scenario.json").read_text())
    for c in s["clusters"]:
        c["nodes"] = 100_000
        c["traffic"]["mean_rate"] = 10.0
    (edited / "scenario.json").write_text(json.dumps(s))
    result = replay_cli(edited, "--out", tmp_path / "page.html")
    assert result.exit_code == 2 and "budget" in result.output and "Traceback" not in result.output, result.output
