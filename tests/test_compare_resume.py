"""An interrupted `collector-sim compare` (Ctrl-C, then a real SIGKILL of the running process)
continues with --resume and runs only the episodes that are missing."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import time
from contextlib import contextmanager
from pathlib import Path

from simulator.app.compare.plan import build_plan
from simulator.app.compare.publish import publish
from simulator.app.compare.sweep import run_sweep
from simulator.scenario import load_scenario
from tests.support import CLI, ROOT, short_copy


PLANNERS = "greedy,tsp"
SEEDS = 20


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def episodes(out: Path) -> dict[str, dict]:
    found = {}
    for p in (out / "episodes").glob("*.json"):
        if not p.name.startswith("."):
            found[p.name] = json.loads(p.read_text())
    return found


def start(scenario: Path, out: Path, *extra: str) -> subprocess.Popen:
    """The sweep as a subprocess, at a lower priority than this test: on a loaded machine the sweep
    must not be able to finish all its episodes while the test waits for its turn to interrupt it
    (it once did, with the whole suite running on two cores)."""
    cmd = [*CLI, "compare", str(scenario), "--planners", PLANNERS, "--seeds", str(SEEDS), "--out", str(out),
           "--workers", "1", "-q", *extra]
    # nice execs the command: the pid is the sweep's. It starts with Ctrl-C's default action, as from a
    # terminal: an ignored SIGINT is inherited across exec, and Python then installs no handler, so a
    # test process that ignores it (one did, once another test had run in the same worker) would
    # start a sweep that Ctrl-C cannot stop.
    return subprocess.Popen(["nice", "-n", "10", *cmd], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, preexec_fn=_default_sigint)


@contextmanager
def stopped_at_exit(proc: subprocess.Popen):
    """``proc``, killed (by its own pid) when the block leaves while it still runs."""
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def wait_for_episodes(proc: subprocess.Popen, out: Path, at_least: int, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while len(episodes(out)) < at_least:
        assert proc.poll() is None, f"sweep ended before it could be interrupted: {proc.stderr.read()}"
        assert time.monotonic() < deadline, "no progress"
        time.sleep(0.01)


def proc_status(pid: int) -> dict[str, str] | None:
    """The fields of /proc/PID/status (None once the process is gone)."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return None
    return dict(line.split(":\t", 1) for line in text.splitlines() if ":\t" in line)


def sigint_of(pid: int) -> str:
    status = proc_status(pid)
    if status is None:
        return "gone"
    bit = 1 << (signal.SIGINT - 1)
    return "ignored" if int(status["SigIgn"], 16) & bit else "caught" if int(status["SigCgt"], 16) & bit else "default"


def gone(pid: int) -> bool:
    status = proc_status(pid)
    return status is None or status["State"].startswith("Z")


def test_resume_after_ctrl_c_and_sigkill_runs_only_the_missing_episodes(tmp_path):
    # 12 h episodes: long enough that the sweep is still running when the signal lands, even on a
    # loaded machine (with 4 h ones the faster planners finished all 40 before a starved test could
    # send it). (Three full runs on 2026-12-24 failed here for another reason: the sweep had
    # inherited an ignored SIGINT, see start.)
    scenario = short_copy(tmp_path, "diurnal.yaml", horizon_s=43200)
    out = tmp_path / "cmp"
    total = 2 * SEEDS

    with stopped_at_exit(start(scenario, out)) as first:
        wait_for_episodes(first, out, 3)
        disposition = sigint_of(first.pid)
        first.send_signal(signal.SIGINT)
        _, err = first.communicate(timeout=60)
    assert first.returncode == 130, f"{err} [test process SIGINT handler: {signal.getsignal(signal.SIGINT)!r}; sweep's: {disposition}]"
    assert "--resume" in err and "Traceback" not in err
    after_first = episodes(out)
    assert 3 <= len(after_first) < total

    with stopped_at_exit(start(scenario, out, "--resume")) as second:
        wait_for_episodes(second, out, len(after_first) + 3)
        os.kill(second.pid, signal.SIGKILL)
        second.wait(timeout=30)
    after_second = episodes(out)
    assert len(after_first) < len(after_second) < total
    # The killed sweep's pool workers leave with it instead of lingering.
    workers = {r["pid"] for r in after_second.values()} - {r["pid"] for r in after_first.values()}
    deadline = time.monotonic() + 10
    while not all(gone(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert workers and all(gone(p) for p in workers)
    # Episodes that finished earlier are untouched.
    for name, rec in after_first.items():
        assert after_second[name] == rec

    third = subprocess.run([*CLI, "compare", str(scenario), "--planners", PLANNERS, "--seeds", str(SEEDS),
                            "--out", str(out), "--workers", "2", "-q", "--resume"],
                           cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert third.returncode == 0, third.stderr
    final = episodes(out)
    assert len(final) == total
    for name, rec in after_second.items():
        assert final[name] == rec
    new = [r for name, r in final.items() if name not in after_second]
    assert len(new) == total - len(after_second)
    assert len({r["run_id"] for r in new}) == 1
    assert f"{total - len(after_second)} run now, {len(after_second)} from an earlier run" in third.stderr.replace("\n", " ")

    # And the pieced-together sweep says exactly what an uninterrupted one says.
    fresh = tmp_path / "fresh"
    plan = build_plan([(scenario, load_scenario(scenario))], PLANNERS.split(","), SEEDS)
    result = run_sweep(plan, fresh, workers=2)
    publish(fresh, plan, result.records, "tsp")
    assert (fresh / "results.csv").read_text() == (out / "results.csv").read_text()
    assert (fresh / "summary.json").read_text() == (out / "summary.json").read_text()
    assert len(read_csv(out / "results.csv")) == total


def test_resume_reruns_the_episodes_of_a_planner_whose_model_changed(tmp_path):
    """A planner name (or NAME@MODEL) that names other weights than the stored episodes were run
    with is run again; planners without a model and unchanged models are reused."""
    import shutil

    from simulator.app.compare.store import EpisodeStore
    from simulator.app.compare.sweep import pending_specs

    models = tmp_path / "models"
    models.mkdir()
    for suffix in (".safetensors", ".json"):
        shutil.copy(ROOT / "planners" / "dqn" / "models" / f"target{suffix}", models / f"t{suffix}")
    scenario = short_copy(tmp_path, "diurnal.yaml", horizon_s=1800)
    planners = ["greedy", f"dqn-target@{models / 't'}"]
    plan = lambda: build_plan([(scenario, load_scenario(scenario))], planners, 2)  # noqa: E731
    out = tmp_path / "cmp"
    run_sweep(plan(), out, workers=1)
    store = EpisodeStore(out)
    todo, done = pending_specs(plan(), store)
    assert not todo and len(done) == 4
    meta = json.loads((models / "t.json").read_text())
    meta["command"] = [*meta["command"], "--retouched"]  # other bytes, the same loadable model
    (models / "t.json").write_text(json.dumps(meta))
    todo, done = pending_specs(plan(), store)
    assert sorted((s.planner, s.seed) for s in todo) == sorted((planners[1], s.seed) for s in plan().specs[:2])
    assert all(rec["planner"] == "greedy" for rec in done.values())


def test_a_resume_after_the_scenario_seed_moved_reports_like_a_fresh_sweep(tmp_path):
    """The report's replay links and trajectories are those of the plan's first seed only: a
    record reused from an earlier plan, where it was the first seed, carries its own pictures."""
    from tests.support import invoke

    def sweep(out: Path, seed: int, *extra) -> None:
        r = invoke("compare", short_copy(tmp_path, "diurnal", 1800, seed=seed), "--planners", "greedy,random",
                   "--seeds", 2, "--out", out, "--workers", 1, "-q", *extra)
        assert r.exit_code == 0, r.output

    sweep(tmp_path / "resumed", 5)
    sweep(tmp_path / "resumed", 4, "--resume")
    sweep(tmp_path / "fresh", 4)
    report = {name: (tmp_path / name / "report.md").read_text() for name in ("resumed", "fresh")}
    assert "diurnal__greedy__5.replay.html" not in report["resumed"]
    assert report["resumed"] == report["fresh"]
    for name in ("summary.csv", "summary.json"):
        assert (tmp_path / "resumed" / name).read_bytes() == (tmp_path / "fresh" / name).read_bytes()
    rows = read_csv(tmp_path / "fresh" / "summary.csv")
    summary = json.loads((tmp_path / "fresh" / "summary.json").read_text())["summary"]
    assert {r["n"] for r in rows} and all(
        int(r["n"]) == next(s for s in summary if s["planner"] == r["planner"])["metrics"][r["metric"]]["n"] for r in rows)


HANGING_PLANNER = """
import time
from planners.greedy import GreedyPlanner

class Hang(GreedyPlanner):
    name = "hang"

    def reset(self, seed=None):
        self.seed = seed

    def decide(self, obs):
        if self.seed == 2:  # one episode never ends
            time.sleep(3600)
        return super().decide(obs)
"""


def test_ctrl_c_stops_a_sweep_whose_planner_hangs_and_leaves_no_worker(tmp_path):
    """Ctrl-C used to wait for the running episodes to end: forever for a hung planner (a review
    found it). The workers running episodes are stopped (they also leave once the sweep is gone)."""
    (tmp_path / "hang_plugin.py").write_text(HANGING_PLANNER)
    scenario = short_copy(tmp_path, "static.yaml", horizon_s=1800)
    out = tmp_path / "cmp"
    cmd = [*CLI, "compare", str(scenario), "--planners", "hang_plugin:Hang", "--seeds", "4", "--out", str(out),
           "--workers", "2", "-q"]
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{ROOT}"}
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_sigint)
    with stopped_at_exit(proc):
        wait_for_episodes(proc, out, 1, timeout=120)  # seed 1 done; seed 2 hangs in its worker
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)  # it waited for the hung episode forever
        assert proc.returncode == 130 and "interrupted" in err


def test_a_second_sweep_into_a_folder_being_written_is_refused(tmp_path):
    """Two sweeps into one --out both said they succeeded, and one's results were overwritten."""
    from tests.support import invoke

    scenario = short_copy(tmp_path, "diurnal.yaml", horizon_s=43200)
    out = tmp_path / "cmp"
    with stopped_at_exit(start(scenario, out)) as first:
        wait_for_episodes(first, out, 1)
        second = invoke("compare", scenario, "--planners", "greedy", "--seeds", 2, "--out", out, "--resume", "-q")
        assert second.exit_code == 2 and "another collector-sim compare is writing this folder" in second.output
    again = invoke("compare", scenario, "--planners", "greedy", "--seeds", 1, "--out", tmp_path / "other", "-q")
    assert again.exit_code == 0, again.output  # the lock is per folder


def test_sigterm_stops_a_sweep_as_ctrl_c_does_with_exit_143(tmp_path):
    """Found by a review: SIGTERM ended the sweep with 143 and nothing on stderr."""
    scenario = short_copy(tmp_path, "diurnal.yaml", horizon_s=43200)
    out = tmp_path / "cmp"
    with stopped_at_exit(start(scenario, out)) as sweep:
        wait_for_episodes(sweep, out, 1)
        sweep.send_signal(signal.SIGTERM)
        _, err = sweep.communicate(timeout=60)
    assert sweep.returncode == 143, err
    assert "terminated;" in err and "--resume" in err and "Traceback" not in err, err
