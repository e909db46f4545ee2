"""The report writer of `collector-sim compare` on summaries built by hand (issue #14): a metric
that is the same on every seed, a figure or cell that cannot be drawn, random summaries
(hypothesis), empty charts, the best-value star and the CI brackets of report.html."""

from __future__ import annotations

from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from simulator.app.compare import figures, report, stats
from simulator.metrics import HEADLINE

V = 1986546.503  # the energy: np.mean of three of it is 2.3e-10 below it
PNG = b"\x89PNG\r\n\x1a\n"


def cell(mean, lo=None, hi=None, n=3) -> dict:
    return {"n": n, "mean": mean, "median": mean, "iqm": mean, "ci_low": lo, "ci_high": hi}


def row(scenario: str, planner: str, metrics: dict, n_ok: int = 3) -> dict:
    return {"scenario": scenario, "planner": planner, "n_episodes": 3, "n_ok": n_ok, "n_failed": 3 - n_ok, "errors": [],
            "metrics": {m: metrics.get(m, cell(0.5, 0.4, 0.6)) for m in HEADLINE}}


def document(summary: list[dict], paired: list[dict] = (), scenarios=("w",), planners=("dqn-target", "tsp")) -> dict:
    return {"sweep": {"n_seeds": 3, "planners": list(planners),
                      "scenarios": [{"name": s, "file": f"{s}.yaml", "seeds": [1, 2, 3]} for s in scenarios]},
            "reference": planners[-1], "summary": summary, "paired": list(paired)}


def records(scenarios=("w",), planners=("dqn-target", "tsp")) -> list[dict]:
    out = []
    for sc in scenarios:
        for j, pl in enumerate(planners):
            for seed in (1, 2, 3):
                out.append({"scenario": sc, "planner": pl, "seed": seed, "status": "ok", "error": None, "metrics": {},
                            "buffered": {"t_s": [0.0, 60.0, 120.0], "bits": [0.0, 1e5 * (j + 1), 5e4]},
                            "relays": [{"id": 0, "visits": j + 1}, {"id": 1, "visits": seed}]})
    return out


class Page(HTMLParser):
    def __init__(self, text: str):
        super().__init__()
        self.stack, self.errors, self.images, self.fails = [], [], 0, []
        self._in_fail = False
        self.text = ""
        self.feed(text)
        self.close()

    def handle_starttag(self, tag, attrs):
        if tag not in ("img", "meta", "br"):
            self.stack.append(tag)
        self.images += tag == "img"
        self._in_fail = dict(attrs).get("class") == "fail"

    def handle_endtag(self, tag):
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(tag)
        else:
            self.stack.pop()

    def handle_data(self, data):
        self.text += data
        if self._in_fail:
            self.fails.append(data)
            self._in_fail = False


def write(tmp_path: Path, summary: list[dict], **kw) -> tuple[report.Written, str, Page]:
    written = report.write_report(tmp_path, records(), document(summary, **kw), {})
    md = (tmp_path / "report.md").read_text()
    page = Page((tmp_path / "report.html").read_text())
    assert page.errors == [] and page.stack == []
    return written, md, page


# --- a metric that is the same on every seed ------------------------------------------------------


@pytest.mark.parametrize("source", ["describe", "as computed before the fix"])
def test_a_constant_metric_gets_the_whole_report(tmp_path, source):
    if source == "describe":
        energy = stats.describe([V] * 3)
        assert energy["mean"] == energy["ci_low"] == energy["ci_high"] == V
    else:  # a summary.json written before the fix: mean 2.3e-10 below its own [v, v] interval
        energy = cell(float(np.array([V] * 3).mean()), V, V)
        assert energy["mean"] < energy["ci_low"]
    summary = [row("w", "dqn-target", {"energy_used_j": energy}), row("w", "tsp", {"energy_used_j": cell(2e6, 1.9e6, 2.1e6)})]
    written, md, page = write(tmp_path, summary)
    assert written.problems == [] and "could not draw" not in md and page.fails == []
    for m in HEADLINE:
        assert (tmp_path / "figures" / f"metric-{m}.png").read_bytes().startswith(PNG), m
    assert (tmp_path / "figures" / "visits-w.png").is_file() and (tmp_path / "figures" / "buffered-w.png").is_file()
    assert page.images == len(HEADLINE) + 2
    line = next(ln for ln in md.splitlines() if ln.startswith("| dqn-target |"))
    assert "**1,986.5 [1,986.5, 1,986.5]** ★" in line  # the bracket contains the mean it is printed with


def test_a_report_leaves_no_picture_of_an_earlier_one_beside_it(tmp_path):
    """A resume that drops a planner: its trajectory PNG of the earlier report goes too."""
    (tmp_path / "figures").mkdir()
    stale = tmp_path / "figures" / "trajectory-w-greedy.png"
    stale.write_bytes(PNG)
    own = tmp_path / "figures" / "my_plot.png"  # --out may be any folder: the user's own picture stays
    own.write_bytes(PNG)
    summary = [row("w", "dqn-target", {}), row("w", "tsp", {})]
    written, md, page = write(tmp_path, summary)
    assert not stale.exists() and "greedy" not in md
    kept = sorted(p.name for p in (tmp_path / "figures").glob("*.png") if p != own)
    assert kept == sorted([f"metric-{m}.png" for m in HEADLINE] + ["visits-w.png", "buffered-w.png"])
    assert own.read_bytes() == PNG and page.images == len(kept)


def test_error_bars_are_never_negative():
    below, above = figures.error_bar(V - 2.3e-10, V, V)  # the cell: matplotlib got below = -2.3e-10
    assert below == 0.0 and 0.0 <= above < 1e-9
    assert figures.error_bar(5.0, 4.0, 7.0) == (1.0, 2.0)
    assert figures.error_bar(5.0, 6.0, 4.0) == (0.0, 0.0)  # an interval that misses its mean altogether
    assert figures.error_bar(5.0, None, float("nan")) == (0.0, 0.0)


# --- one failure costs only itself ---------------------------------------------------------------


def test_a_broken_figure_leaves_report_md_and_html(tmp_path, monkeypatch):
    real = figures.metric_bars

    def metric_bars(summary, scenarios, planners, metric):
        if metric == "bits_per_joule":
            raise ValueError("'yerr' must not contain negative values")
        return real(summary, scenarios, planners, metric)

    monkeypatch.setattr(figures, "metric_bars", metric_bars)
    (tmp_path / "figures").mkdir()
    (tmp_path / "figures" / "metric-bits_per_joule.png").write_bytes(PNG)  # from an earlier run
    written, md, page = write(tmp_path, [row("w", "dqn-target", {}), row("w", "tsp", {})])
    assert written.problems == ["figures/metric-bits_per_joule.png: ValueError: 'yerr' must not contain negative values"]
    note = ("could not draw: bits per joule per planner and scenario (figures/metric-bits_per_joule.png): "
            "ValueError: 'yerr' must not contain negative values")
    assert note in md and page.fails == [note]
    assert not (tmp_path / "figures" / "metric-bits_per_joule.png").exists()  # no stale picture beside the note
    for m in set(HEADLINE) - {"bits_per_joule"}:
        assert (tmp_path / "figures" / f"metric-{m}.png").is_file()
    assert page.images == len(HEADLINE) - 1 + 2
    assert [p.name for p in written.paths] == ["report.md", "report.html"]


def test_a_broken_cell_or_section_costs_only_itself(tmp_path):
    summary = [row("w", "dqn-target", {"collection_ratio": {"n": 3, "mean": 0.9}}), row("w", "tsp", {})]  # no CI fields
    paired = [{"scenario": "w", "planner": "dqn-target", "metric": "energy_used_j", "n_pairs": 3}]  # fields missing
    written, md, page = write(tmp_path, summary, paired=paired)
    assert written.problems == ["w headline, dqn-target collection ratio: KeyError: 'ci_low'",
                                "w paired, dqn-target energy_used_j: KeyError: 'ci_low'"]
    line = next(ln for ln in md.splitlines() if ln.startswith("| dqn-target |"))
    assert line.split(" | ")[2] == "could not draw: KeyError: 'ci_low'"
    assert "0.50 [0.40, 0.60]" in line  # the row's other cells are drawn
    assert md.count("could not draw: KeyError: 'ci_low'") == 1 + 4  # the cell, the paired row's four value cells
    assert page.fails == ["could not draw: KeyError: 'ci_low'"] * 5  # styled as failures in report.html
    assert "## Metrics with confidence intervals" in md and page.images == len(HEADLINE) + 2

    written = report.write_report(tmp_path, records(), {**document(summary), "paired": None}, {})
    md = (tmp_path / "report.md").read_text()
    assert any(p.startswith("paired differences: TypeError") for p in written.problems)
    assert "could not draw: paired differences: TypeError" in md and "## Headline" in md and "## Scenario w" in md


# --- random summaries never make a writer raise --------------------------------------------------

ANY = st.one_of(st.none(), st.floats(allow_nan=True, allow_infinity=True))
REAL = st.one_of(st.none(), st.floats(min_value=-1e12, max_value=1e12))  # chart-sized values


def summaries(values):
    metric = st.fixed_dictionaries({"n": st.integers(0, 50), "mean": values, "median": values, "iqm": values,
                                    "ci_low": values, "ci_high": values})
    return st.lists(st.fixed_dictionaries({m: metric for m in HEADLINE}), min_size=4, max_size=4).map(
        lambda ms: [row(sc, pl, ms[2 * i + j]) for i, sc in enumerate(("w", "v")) for j, pl in enumerate(("dqn-target", "tsp"))])


def paired_rows(values):
    return st.lists(st.fixed_dictionaries({
        "scenario": st.sampled_from(["w", "v"]), "planner": st.just("dqn-target"), "metric": st.sampled_from(HEADLINE),
        "better": st.just("lower"), "n_pairs": st.integers(0, 10), "mean_diff": values, "ci_low": values, "ci_high": values,
        "prob_improvement": values, "poi_ci_low": values, "poi_ci_high": values,
        "wins": st.integers(0, 5), "ties": st.integers(0, 5), "losses": st.integers(0, 5)}), max_size=6)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(summary=summaries(ANY), paired=paired_rows(ANY))
def test_the_table_writers_never_raise(summary, paired):
    for sc in ("w", "v"):
        for table in (report.headline_table(summary, sc, ["dqn-target", "tsp"]), report.paired_table(paired, sc)):
            blocks = [report.Block("table", table=table)]
            assert "could not draw" not in report.to_markdown(blocks) + report.to_html(blocks)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(summary=summaries(REAL), metric=st.sampled_from(HEADLINE))
def test_the_metric_chart_never_raises(summary, metric):
    try:
        png = figures.metric_bars(summary, ["w", "v"], ["dqn-target", "tsp"], metric)
    except figures.Empty as e:
        assert str(e).startswith("No ")
        return
    assert png.startswith(PNG)


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(summary=summaries(ANY), paired=paired_rows(ANY))
def test_the_report_writer_never_raises(tmp_path_factory, summary, paired):
    out = tmp_path_factory.mktemp("random")
    doc = document(summary, paired, scenarios=("w", "v"))
    written = report.write_report(out, records(("w", "v")), doc, {})
    md, html = (out / "report.md").read_text(), (out / "report.html").read_text()
    # Whatever went wrong is both in the page and in the list the command exits 1 on.
    assert md.count("could not draw") >= len(written.problems)
    assert bool(written.problems) == ("could not draw" in md) == ("could not draw" in html)
    assert (out / "report.html").stat().st_size > 0


# --- empty charts, the star, the brackets --------------------------------------------------------


def test_an_empty_chart_is_a_sentence(tmp_path):
    failed = [row("w", pl, {"latency_mean_s": cell(None, n=0)}, n_ok=0) for pl in ("dqn-target", "tsp")]
    with pytest.raises(figures.Empty, match="no planner has a value in any scenario"):
        figures.metric_bars(failed, ["w"], ["dqn-target", "tsp"], "latency_mean_s")
    idle = [{**r, "relays": [{"id": 0, "visits": 0}]} for r in records()]
    with pytest.raises(figures.Empty, match="no planner visited a relay"):
        figures.visits_per_relay(idle, "w", ["dqn-target", "tsp"])
    with pytest.raises(figures.Empty, match="no successful episode"):
        figures.buffered_over_time([{**r, "status": "failed"} for r in records()], "w", ["dqn-target", "tsp"])
    summary = [row("w", pl, {"latency_mean_s": cell(None, n=0)}) for pl in ("dqn-target", "tsp")]  # nothing delivered
    written, md, page = write(tmp_path, summary)
    assert written.problems == [] and not (tmp_path / "figures" / "metric-latency_mean_s.png").exists()
    assert "No latency mean (s) chart: no planner has a value in any scenario" in md
    assert page.images == len(HEADLINE) - 1 + 2
    line = next(ln for ln in md.splitlines() if ln.startswith("| dqn-target |"))
    assert line.split(" | ")[1] == "3/3" and line.split(" | ")[6] == "–"  # no latency without deliveries: not "failed"


def test_an_all_zero_chart_is_a_sentence(tmp_path):
    zero = cell(0.0, 0.0, 0.0)
    summary = [row("w", "dqn-target", {"depleted": zero}), row("w", "tsp", {"depleted": zero})]
    with pytest.raises(figures.Empty, match="No depletion failures chart: 0 for every planner in every scenario"):
        figures.metric_bars(summary, ["w"], ["dqn-target", "tsp"], "depleted")
    written, md, page = write(tmp_path, summary)
    assert written.problems == [] and not (tmp_path / "figures" / "metric-depleted.png").exists()
    assert "No depletion failures chart: 0 for every planner in every scenario." in md
    assert page.images == len(HEADLINE) - 1 + 2


def test_the_star_marks_the_best_only_where_it_discriminates():
    def summary(*means):
        return [row("w", pl, {"depleted": cell(m)}) for pl, m in zip(("a", "b", "c"), means)]

    assert stats.marked_best(summary(0.0, 0.0, 0.0), "w", "depleted") == set()  # "0/3 ★" on every row says nothing
    assert stats.marked_best(summary(0.0, 0.0, 1 / 3), "w", "depleted") == {"a", "b"}
    assert stats.marked_best(summary(0.1 + 0.2, 0.3, 0.5), "w", "depleted") == {"a", "b"}  # equal up to round-off
    assert stats.marked_best(summary(0.0, None, None), "w", "depleted") == set()  # nobody to be better than
    table = report.headline_table(summary(0.0, 0.0, 0.0), "w", ["a", "b", "c"])
    assert [r[-1].text for r in table.rows] == ["0/3"] * 3 and not any(c.best for r in table.rows for c in r)


def test_ci_brackets_do_not_wrap_in_report_html():
    table = report.headline_table([row("w", "a", {}), row("w", "b", {"collection_ratio": cell(0.7, 0.6, 0.8)})], "w", ["a", "b"])
    html = report.to_html([report.Block("table", table=table)])
    assert ".ci{white-space:nowrap}" in html
    assert '<td class="best">0.7000 <span class="ci">[0.6000, 0.8000]</span> ★</td>' in html
    assert '<td>0.5000 <span class="ci">[0.4000, 0.6000]</span></td>' in html
