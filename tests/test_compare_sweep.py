"""`collector-sim compare` sweeps: pairing, determinism across worker counts, failed episodes,
report files, bad input. Scenarios are shortened copies of shipped ones (half an hour)."""

from __future__ import annotations

import base64
import csv
import io
import json
import os
import re
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from simulator.app.compare.plan import build_plan, parse_planner_list, sweep_seeds
from simulator.app.compare.publish import publish
from simulator.app.compare.stats import DIRECTION
from simulator.app.compare.sweep import run_sweep
from simulator.metrics import HEADLINE
from simulator.scenario import load_scenario
from tests.support import run_cli, short_copy

def plan_for(paths, planners, n):
    return build_plan([(p, load_scenario(p)) for p in paths], planners, n)


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def scenarios(tmp_path_factory):
    d = tmp_path_factory.mktemp("scenarios")
    return [short_copy(d, "diurnal.yaml"), short_copy(d, "burst.yaml")]


@pytest.fixture(scope="module")
def sweep_w2(scenarios, tmp_path_factory):
    out = tmp_path_factory.mktemp("w2")
    plan = plan_for(scenarios, ["greedy", "tsp", "random", "no_such_planner"], 4)
    result = run_sweep(plan, out, workers=2)
    publish(out, plan, result.records, "tsp")
    return plan, out, result


def test_every_planner_saw_the_same_documented_seeds(sweep_w2):
    plan, out, _ = sweep_w2
    rows = read_csv(out / "results.csv")
    assert len(rows) == 2 * 4 * 4
    for name, _, scenario in plan.scenarios:
        want = [str(s) for s in sweep_seeds(scenario, 4)]
        assert want == [str(scenario.seed + i) for i in range(4)]
        for planner in plan.planners:
            assert [r["seed"] for r in rows if r["scenario"] == name and r["planner"] == planner] == want
        # Paired means the same world: with no depletion, the data generated depends on the seed only.
        ok = [r for r in rows if r["scenario"] == name and r["status"] == "ok"]
        assert all(r["depleted"] == "0" for r in ok)
        by_seed = {}
        for r in ok:
            by_seed.setdefault(r["seed"], set()).add(r["data_generated_bits"])
        assert all(len(v) == 1 for v in by_seed.values())
        assert len({next(iter(v)) for v in by_seed.values()}) > 1  # and different seeds differ


def test_same_numbers_whatever_the_worker_count(sweep_w2, tmp_path):
    plan, out2, _ = sweep_w2
    out1 = tmp_path / "w1"
    result = run_sweep(plan, out1, workers=1)
    publish(out1, plan, result.records, "tsp")
    assert len({r["pid"] for r in result.records if "pid" in r}) == 1
    for name in ("results.csv", "summary.csv", "summary.json", "report.md"):
        assert (out1 / name).read_text() == (out2 / name).read_text(), name


def test_failed_episodes_are_reported_and_the_rest_completes(sweep_w2):
    plan, out, result = sweep_w2
    rows = read_csv(out / "results.csv")
    bad = [r for r in rows if r["planner"] == "no_such_planner"]
    assert len(bad) == 8 and all(r["status"] == "failed" for r in bad)
    assert all("unknown planner 'no_such_planner'" in r["error"] and r["collection_ratio"] == "" for r in bad)
    assert all(r["status"] == "ok" and r["error"] == "" for r in rows if r["planner"] != "no_such_planner")
    doc = json.loads((out / "summary.json").read_text())
    for row in doc["summary"]:
        assert row["n_ok"] + row["n_failed"] == 4
        if row["planner"] == "no_such_planner":
            assert row["n_failed"] == 4 and row["metrics"]["collection_ratio"]["mean"] is None
    report = (out / "report.md").read_text()
    assert "## Failed episodes" in report and "unknown planner 'no_such_planner'" in report


def test_summary_agrees_with_results_csv(sweep_w2):
    plan, out, _ = sweep_w2
    rows = [r for r in read_csv(out / "results.csv") if r["status"] == "ok"]
    doc = json.loads((out / "summary.json").read_text())
    assert doc["reference"] == "tsp"
    for row in doc["summary"]:
        for metric in HEADLINE:
            values = [float(r[metric]) for r in rows if r["scenario"] == row["scenario"] and r["planner"] == row["planner"]]
            d = row["metrics"][metric]
            if not values:
                continue
            assert d["n"] == len(values)
            assert d["mean"] == pytest.approx(np.mean(values))
            assert d["median"] == pytest.approx(np.median(values))
            assert min(values) <= d["iqm"] <= max(values)
            assert d["ci_low"] <= d["mean"] + 1e-9 and d["mean"] <= d["ci_high"] + 1e-9
    for p in doc["paired"]:
        seeds = {r["seed"]: float(r[p["metric"]]) for r in rows if r["scenario"] == p["scenario"] and r["planner"] == p["planner"]}
        ref = {r["seed"]: float(r[p["metric"]]) for r in rows if r["scenario"] == p["scenario"] and r["planner"] == "tsp"}
        common = sorted(set(seeds) & set(ref))
        assert p["n_pairs"] == len(common)
        if common:
            diffs = [seeds[s] - ref[s] for s in common]
            assert p["mean_diff"] == pytest.approx(np.mean(diffs))
            better = sum(DIRECTION[p["metric"]] * d > 0 for d in diffs) + 0.5 * sum(d == 0 for d in diffs)
            assert p["prob_improvement"] == pytest.approx(better / len(common))


class _Html(HTMLParser):
    def __init__(self):
        super().__init__()
        self.stack, self.images, self.tables, self.errors = [], [], [], []
        self._row = None

    def handle_starttag(self, tag, attrs):
        if tag not in ("img", "meta", "br"):
            self.stack.append(tag)
        a = dict(attrs)
        if tag == "img":
            self.images.append(a.get("src", ""))
        elif tag == "table":
            self.tables.append([])
        elif tag == "tr":
            self._row = []
        elif tag == "td":
            self._row.append(["", a.get("class") == "best"])

    def handle_endtag(self, tag):
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"unbalanced </{tag}> (open: {self.stack[-3:]})")
        else:
            self.stack.pop()
        if tag == "tr" and self._row:
            self.tables[-1].append(self._row)

    def handle_data(self, data):
        if self._row is not None and self.stack and self.stack[-1] == "td":
            self._row[-1][0] += data


def test_report_files_are_present_and_well_formed(sweep_w2):
    from PIL import Image

    plan, out, _ = sweep_w2
    for name in ("results.csv", "summary.csv", "summary.json", "report.md", "report.html", "sweep.json"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0
    assert not [p for p in out.rglob(".*")], "no temporary files left behind"
    umask = os.umask(0)
    os.umask(umask)
    for name in ("results.csv", "report.html", "episodes"):  # shareable, as plain open() would make them
        for p in [out / name] if name != "episodes" else list((out / name).iterdir())[:3]:
            assert p.stat().st_mode & 0o777 == 0o666 & ~umask, p
    parser = _Html()
    parser.feed((out / "report.html").read_text())
    parser.close()
    assert parser.errors == [] and parser.stack == []
    # Self-contained: every image is an embedded PNG that decodes.
    n_ok_planners = 3
    md = (out / "report.md").read_text()
    n_empty = md.count(" chart: 0 for every planner in every scenario.")  # said in a sentence, not drawn
    assert len(parser.images) == len(HEADLINE) - n_empty + 2 * (n_ok_planners + 2)
    for src in parser.images:
        assert src.startswith("data:image/png;base64,")
        img = Image.open(io.BytesIO(base64.b64decode(src.split(",", 1)[1])))
        img.load()
        assert img.format == "PNG" and img.size[0] > 100 and img.size[1] > 100
    # Headline tables (one per scenario, first in the page): one row per planner, and in every metric
    # column the marked cell holds the best mean of summary.json.
    doc = json.loads((out / "summary.json").read_text())
    for table, (scenario, _, _) in zip(parser.tables, plan.scenarios):
        assert [row[0][0] for row in table] == plan.planners
        for j, metric in enumerate(HEADLINE):
            marked = {row[0][0] for row in table if row[2 + j][1]}
            means = {r["planner"]: r["metrics"][metric]["mean"] for r in doc["summary"]
                     if r["scenario"] == scenario and r["metrics"][metric]["mean"] is not None}
            best = (max if DIRECTION[metric] > 0 else min)(means.values())
            tied = {p for p, v in means.items() if v == pytest.approx(best)}
            assert marked == (tied if tied != set(means) else set())  # no star where every planner ties
    for target in re.findall(r"\]\((figures/[^)]+)\)", md):
        assert (out / target).is_file(), target
    # One replay page per scenario and planner (the first seed), linked from both reports.
    replays = re.findall(r"\]\((episodes/[^)]+\.replay\.html)\)", md)
    assert len(replays) == len(plan.scenarios) * n_ok_planners
    for target in replays:
        assert (out / target).read_text().startswith("<!DOCTYPE html>") and f'href="{target}"' in (out / "report.html").read_text()
    assert "Paired differences against tsp" in md


def test_a_planner_that_raises_and_dqn_do_not_stop_the_sweep(scenarios, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parent)}
    out = tmp_path / "cmp"
    planners = "tsp,dqn,test_compare_doubles:ExplodingPlanner"
    r = run_cli("compare", scenarios[0], "--planners", planners, "--seeds", 4, "--out", out, "--workers", 2, "-q", env=env)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    rows = read_csv(out / "results.csv")
    assert len(rows) == 12
    boom = {int(r["seed"]): r for r in rows if r["planner"].endswith("ExplodingPlanner")}
    for seed, row in boom.items():
        if seed % 2:
            assert row["status"] == "failed" and f"RuntimeError: boom on seed {seed}" in row["error"]
        else:
            assert row["status"] == "ok" and float(row["collection_ratio"]) > 0
    dqn = [r for r in rows if r["planner"] == "dqn"]
    assert len(dqn) == 4 and all(r["status"] == "ok" for r in dqn)  # the shipped model loads and flies
    assert all(r["status"] == "ok" for r in rows if r["planner"] == "tsp")
    stored = json.loads(next((out / "episodes").glob("*ExplodingPlanner*__3.json")).read_text())
    assert stored["status"] == "failed" and "boom" in stored["traceback"]


def test_an_episode_that_kills_its_worker_fails_alone(scenarios, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parent)}
    out = tmp_path / "cmp"
    r = run_cli("compare", scenarios[0], "--planners", "tsp,test_compare_doubles:SuicidalPlanner", "--seeds", 4,
                "--out", out, "--workers", 2, "-q", env=env)
    assert r.returncode == 0, r.stderr
    rows = read_csv(out / "results.csv")
    assert len(rows) == 8
    for row in rows:
        if row["planner"] == "tsp" or int(row["seed"]) % 2 == 0:
            assert row["status"] == "ok", row
        else:
            assert row["status"] == "failed" and row["error"].startswith("WorkerDied"), row


@pytest.mark.parametrize(
    "args, says",
    [
        (["missing.yaml"], "no such scenario file"),
        (["{s}", "--planners", "greedy,,tsp"], "--planners"),
        (["{s}", "--planners", "greedy,greedy"], "more than once"),
        (["{s}", "--seeds", "0"], "--seeds 0"),
        (["{s}", "--planners", "greedy,random", "--reference", "tsp"], "--reference tsp"),
        (["{s}", "--backend", "slurm"], "--backend"),
        (["{s}", "{s}"], "also the name of"),
    ],
)
def test_bad_input_is_one_clear_error_and_exit_2(scenarios, tmp_path, args, says):
    args = [a.replace("{s}", str(scenarios[0])) for a in args]
    r = run_cli("compare", *args, "--out", tmp_path / "o")
    assert r.returncode == 2, r.stderr
    assert "error:" in r.stderr and says in r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "o" / "episodes").exists()


def test_backend_ray_without_ray_installed_says_how_to_get_it(scenarios, tmp_path):
    fake = tmp_path / "no_ray"
    (fake / "ray").mkdir(parents=True)
    (fake / "ray" / "__init__.py").write_text("raise ImportError(\"No module named 'ray'\")\n")
    env = {**os.environ, "PYTHONPATH": str(fake)}
    r = run_cli("compare", scenarios[0], "--backend", "ray", "--out", tmp_path / "o", env=env)
    assert r.returncode == 2 and "collector-sim[ray]" in r.stderr and "Traceback" not in r.stderr


def test_an_existing_sweep_needs_resume(sweep_w2):
    plan, out, _ = sweep_w2
    before = sorted(p.stat().st_mtime_ns for p in (out / "episodes").glob("*.json"))
    r = run_cli("compare", *[f for _, f, _ in plan.scenarios], "--seeds", 4, "--out", out)
    assert r.returncode == 2 and "--resume" in r.stderr and "Traceback" not in r.stderr
    assert sorted(p.stat().st_mtime_ns for p in (out / "episodes").glob("*.json")) == before


def test_a_sweep_episode_is_reproduced_by_a_single_run(sweep_w2):
    from planners.registry import make_planner
    from simulator.app.compare.worker import scalar_metrics
    from simulator.episode import run_episode

    plan, out, _ = sweep_w2
    rows = read_csv(out / "results.csv")
    name, path, scenario = plan.scenarios[1]
    seed = sweep_seeds(scenario, 4)[2]
    row = next(r for r in rows if r["scenario"] == name and r["planner"] == "tsp" and r["seed"] == str(seed))
    _, metrics = run_episode(load_scenario(path).with_seed(seed), make_planner("tsp"), record=False)
    for k, v in scalar_metrics(metrics).items():
        assert row[k] == str(v), k


def test_resume_reruns_episodes_of_an_edited_scenario(tmp_path):
    path = short_copy(tmp_path, "static.yaml", horizon_s=900)
    plan = plan_for([path], ["greedy"], 2)
    out = tmp_path / "cmp"
    assert run_sweep(plan, out, workers=1).ran == 2
    assert run_sweep(plan, out, workers=1, resume=True).ran == 0
    edited_text = path.read_text().replace("buffer_bits: 2000000", "buffer_bits: 1000000")
    assert edited_text != path.read_text()
    path.write_text(edited_text)
    edited = plan_for([path], ["greedy"], 2)
    assert run_sweep(edited, out, workers=1, resume=True).ran == 2


def test_planner_list_syntax():
    assert parse_planner_list(" greedy, tsp ,dqn") == ["greedy", "tsp", "dqn"]
    assert parse_planner_list("pkg.mod:MyPlanner") == ["pkg.mod:MyPlanner"]


def test_a_plugin_planner_that_fails_to_import_fails_its_episodes_only(tmp_path, monkeypatch):
    (tmp_path / "broken_plugin.py").write_text("class Planner(:\n    pass\n")  # a SyntaxError on import
    monkeypatch.syspath_prepend(str(tmp_path))
    scenario = short_copy(tmp_path, "static", 1800)
    plan = plan_for([scenario], ["greedy", "broken_plugin:Planner"], 1)
    result = run_sweep(plan, tmp_path / "out", workers=1)
    status = {r["planner"]: r for r in result.records}
    assert status["greedy"]["status"] == "ok"
    assert status["broken_plugin:Planner"]["status"] == "failed" and "SyntaxError" in status["broken_plugin:Planner"]["error"]
