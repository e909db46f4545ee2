"""`collector-sim compare` end to end on a world where metrics are the same on every seed (issue
#14): ``HoverPlanner`` uses one constant float of energy on every seed, and nothing is delivered,
dropped or depleted by either planner in ten minutes. The sweep must write the whole report and
exit 0. A figure that cannot be drawn costs only itself: noted in the page, everything else
written, exit 1 with a message naming it."""

from __future__ import annotations

import csv
import json
import os
import shutil
from pathlib import Path

import pytest

from tests.support import invoke, run_cli, short_copy

HOVER = "test_compare_report_doubles:HoverPlanner"
SEEDS = 3


@pytest.fixture(scope="module")
def constant_sweep(tmp_path_factory):
    d = tmp_path_factory.mktemp("constant")
    scenario = short_copy(d, "static", horizon_s=600)
    out = d / "cmp"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parent)}
    r = run_cli("compare", scenario, "--planners", f"{HOVER},greedy", "--seeds", SEEDS, "--reference", "greedy",
                "--out", out, "--workers", 2, "-q", env=env, timeout=300)
    return scenario, out, r


def test_a_metric_constant_across_seeds_gets_the_whole_report(constant_sweep):
    from PIL import Image

    _, out, r = constant_sweep
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr and "could not draw" not in r.stderr
    with open(out / "results.csv", newline="") as f:
        energy = {row["energy_used_j"] for row in csv.DictReader(f) if row["planner"] == HOVER}
    assert len(energy) == 1  # the world of the issue: one value on every seed
    v = float(energy.pop())
    doc = json.loads((out / "summary.json").read_text())
    d = next(s for s in doc["summary"] if s["planner"] == HOVER)["metrics"]["energy_used_j"]
    assert d["mean"] == d["ci_low"] == d["ci_high"] == d["median"] == d["iqm"] == v
    md, page = (out / "report.md").read_text(), (out / "report.html").read_text()
    assert "could not draw" not in md and "could not draw" not in page
    png = out / "figures" / "metric-energy_used_j.png"
    assert f"](figures/{png.name})" in md
    with Image.open(png) as img:
        assert img.format == "PNG" and img.size[0] > 100
    assert page.count("data:image/png;base64,") == len(list((out / "figures").glob("*.png")))
    # No depletion, nothing dropped: those charts would be empty axes; a sentence says so instead.
    for metric, label in (("depleted", "depletion failures"), ("data_dropped_bits", "data dropped (Mbit)")):
        assert not (out / "figures" / f"metric-{metric}.png").exists()
        assert f"No {label} chart: 0 for every planner in every scenario." in md
    # Both planners have 0/3 depletions: no star in that column (it would single nobody out).
    row = next(line for line in md.splitlines() if line.startswith(f"| {HOVER} |"))
    assert row.split(" | ")[-1] == "0/3 |"


def test_a_figure_that_cannot_be_drawn_costs_only_itself(constant_sweep, tmp_path, monkeypatch):
    from simulator.app.compare import figures

    scenario, done, _ = constant_sweep
    out = tmp_path / "cmp"
    shutil.copytree(done, out)
    before = {p.name for p in (out / "figures").iterdir()}
    assert "visits-static.png" in before

    def broken(*args, **kwargs):
        raise RuntimeError("deliberately broken figure")

    monkeypatch.setattr(figures, "visits_per_relay", broken)
    monkeypatch.syspath_prepend(str(Path(__file__).parent))  # --resume reads HOVER's episodes back, runs none
    r = invoke("compare", scenario, "--planners", f"{HOVER},greedy", "--seeds", SEEDS, "--reference", "greedy",
               "--out", out, "-q", "--resume")
    assert r.exit_code == 1, r.output
    err = " ".join(r.stderr.split())
    assert "the report is incomplete" in err and "figures/visits-static.png: RuntimeError: deliberately broken figure" in err
    assert f"{2 * SEEDS} episodes (0 run now, {2 * SEEDS} from an earlier run), 0 failed" in err
    for name in ("results.csv", "summary.csv", "summary.json", "report.md", "report.html"):
        assert (out / name).stat().st_size > 0, name
    md, page = (out / "report.md").read_text(), (out / "report.html").read_text()
    note = "could not draw: static: visits per relay (figures/visits-static.png): RuntimeError: deliberately broken figure"
    assert note in md
    assert f'<p class="fail">{note}</p>' in page
    # Everything else is there: the other figures, the tables; the stale picture is gone.
    assert {p.name for p in (out / "figures").iterdir()} == before - {"visits-static.png"}
    assert "## Headline" in md and "## Paired differences against greedy" in md and "| greedy |" in md
    assert page.count("data:image/png;base64,") == len(before) - 1
