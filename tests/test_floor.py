"""`collector-sim floor`: the quality floor read off a real compare sweep, and its rules on
hand-made records (paired CI above zero, collection gap, depletions, missing planners)."""

from __future__ import annotations

import json

import pytest

from simulator.app.floor import verdicts
from tests.support import invoke, short_copy


def sweep(values: dict[str, list[tuple[float, float, bool]]]) -> tuple[dict, list[dict]]:
    """A summary.json document and episode records for one scenario 's': planner -> per seed
    (bits/J, collection ratio, depleted)."""
    from simulator.app.compare.stats import summarize

    records = [
        {"scenario": "s", "planner": p, "seed": seed, "status": "ok", "error": None,
         "metrics": {"bits_per_joule": b, "collection_ratio": c, "depleted": d}}
        for p, rows in values.items() for seed, (b, c, d) in enumerate(rows, 1)
    ]
    metrics = ("bits_per_joule", "collection_ratio", "depleted")
    summary = summarize(records, ["s"], list(values), metrics=metrics)
    return {"sweep": {"scenarios": [{"name": "s"}]}, "summary": summary}, records


STATIC = {"greedy": [(10.0, 0.99, False), (10.5, 0.99, False), (9.8, 0.98, False), (10.1, 0.99, False)],
          "tsp": [(9.0, 0.97, False), (9.2, 0.97, False), (9.1, 0.96, False), (9.0, 0.97, False)]}


def test_a_clear_winner_within_the_gap_passes_against_the_best_static_planner():
    doc, recs = sweep({**STATIC, "m": [(12.0, 0.98, False), (12.5, 0.985, False), (11.9, 0.975, False), (12.2, 0.98, False)]})
    (v,) = verdicts(doc, recs, ["m"], ["greedy", "tsp"])
    assert v.passed and v.best_static == "greedy"
    assert v.bits_diff == pytest.approx(2.05) and v.bits_ci_low > 0
    assert v.collection_gap_points == pytest.approx(100 * (0.9875 - 0.98))
    assert "collection 0.75 points below" in v.line()


def test_a_candidate_collecting_more_is_said_to_be_above():
    """Found by a review: the line read "collection -41.51 points below"."""
    doc, recs = sweep({**STATIC, "m": [(30.0, 0.999, False)] * 4})
    (v,) = verdicts(doc, recs, ["m"], ["greedy", "tsp"])
    assert v.collection_gap_points < 0 and f"collection {-v.collection_gap_points:.2f} points above" in v.line()


@pytest.mark.parametrize("why, rows", [
    ("below greedy on one seed: the paired CI reaches below 0",
     [(12.0, 0.99, False), (12.5, 0.99, False), (9.0, 0.99, False), (12.2, 0.99, False)]),
    ("2.5 points below greedy's collection", [(30.0, 0.9625, False)] * 4),
    ("one depletion", [(30.0, 0.99, False), (30.0, 0.99, True), (30.0, 0.99, False), (30.0, 0.99, False)]),
])
def test_each_rule_fails_a_candidate_on_its_own(why, rows):
    doc, recs = sweep({**STATIC, "m": rows})
    (v,) = verdicts(doc, recs, ["m"], ["greedy", "tsp"])
    assert not v.passed, why


def test_a_planner_missing_from_the_sweep_is_a_clear_error():
    doc, recs = sweep(STATIC)
    with pytest.raises(ValueError, match="lookahead"):
        verdicts(doc, recs, ["greedy"], ["lookahead"])


def test_floor_on_a_real_sweep_passes_greedy_over_random_and_fails_the_reverse(tmp_path):
    scenario = short_copy(tmp_path, "diurnal", 5400)
    out = tmp_path / "cmp"
    r = invoke("compare", scenario, "--planners", "greedy,random", "--seeds", 3, "--out", out, "--workers", 1, "-q")
    assert r.exit_code == 0, r.output
    good = invoke("floor", out, "--candidates", "greedy", "--static", "random", "--json", tmp_path / "v.json")
    assert good.exit_code == 0, good.output
    assert good.stdout.startswith("PASS greedy on diurnal: vs random")
    assert json.loads((tmp_path / "v.json").read_text())[0]["passed"] is True
    bad = invoke("floor", out, "--candidates", "random", "--static", "greedy")
    assert bad.exit_code == 1 and bad.stdout.startswith("fail random")
    missing = invoke("floor", tmp_path / "nowhere")
    assert missing.exit_code == 2 and "not a finished compare sweep" in missing.stderr


def test_pooled_weighs_worlds_by_relative_difference_not_by_their_bits_per_joule():
    """A candidate 10% better on three small worlds and 1% worse on one big world passes pooled,
    although its plain mean difference is negative (the big world dominates bits/J)."""
    from simulator.app.compare.stats import summarize
    from simulator.app.floor import pooled_verdicts

    records = []
    for sc, base, factor in (("a", 2.0, 1.1), ("b", 3.0, 1.1), ("c", 4.0, 1.1), ("big", 300.0, 0.99)):
        for seed in range(1, 6):
            for p, b in (("greedy", base * (1 + 0.01 * seed)), ("m", base * (1 + 0.01 * seed) * factor)):
                records.append({"scenario": sc, "planner": p, "seed": seed, "status": "ok", "error": None,
                                "metrics": {"bits_per_joule": b, "collection_ratio": 0.9, "depleted": False}})
    names = ["a", "b", "c", "big"]
    doc = {"sweep": {"scenarios": [{"name": n} for n in names]},
           "summary": summarize(records, names, ["greedy", "m"], metrics=("bits_per_joule", "collection_ratio", "depleted"))}
    (v,) = pooled_verdicts(doc, records, ["m"], ["greedy"])
    assert v.relative and v.passed
    assert v.bits_diff == pytest.approx((3 * 0.1 - 0.01) / 4)
    assert "+7.3% bits/J" in v.line()  # 0.0725 rounds up


def test_a_single_pair_and_failed_episodes_are_reported_not_raised():
    doc, recs = sweep({"greedy": [(10.0, 0.99, False)], "m": [(12.0, 0.99, False)]})
    (v,) = verdicts(doc, recs, ["m"], ["greedy"])
    assert not v.passed and v.bits_ci_low is None
    assert "+2.00 bits/J (CI low n/a)" in v.line()
    doc, recs = sweep({**STATIC, "m": [(30.0, 0.99, False)] * 4})
    doc["summary"] = [dict(row, n_failed=1) if row["planner"] == "m" else row for row in doc["summary"]]
    (v,) = verdicts(doc, recs, ["m"], ["greedy", "tsp"])
    assert not v.passed and v.failed_episodes == 1 and v.line().endswith("1 failed episodes")


def test_a_candidate_without_a_finished_episode_has_no_collection_gap():
    doc, recs = sweep({**STATIC, "m": [(10.0, 0.99, False)] * 4})
    recs = [dict(r, status="failed", metrics=None) if r["planner"] == "m" else r for r in recs]
    from simulator.app.compare.stats import summarize

    doc["summary"] = summarize(recs, ["s"], ["greedy", "tsp", "m"], metrics=("bits_per_joule", "collection_ratio", "depleted"))
    (v,) = verdicts(doc, recs, ["m"], ["greedy", "tsp"])
    assert not v.passed and v.collection_gap_points is None and "collection n/a" in v.line()  # it said 98.75 below


def test_pooled_refuses_a_planner_missing_from_the_sweep():
    from simulator.app.floor import pooled_verdicts

    doc, recs = sweep(STATIC)
    with pytest.raises(ValueError, match="nosuch"):
        pooled_verdicts(doc, recs, ["greedy", "nosuch"], ["tsp"])


def test_only_the_planned_episodes_count_and_every_one_must_be_there(tmp_path):
    from simulator.app.floor import planned_records

    doc = {"sweep": {"planners": ["greedy"], "scenarios": [{"name": "s", "scenario_sha": "new", "seeds": [1, 2]}]}}
    rec = lambda seed, sha: {"scenario": "s", "planner": "greedy", "seed": seed, "scenario_sha": sha}  # noqa: E731
    kept = planned_records(doc, [rec(1, "new"), rec(2, "new"), rec(3, "new"), rec(2, "old"), rec(1, "old")], tmp_path)
    assert kept == [rec(1, "new"), rec(2, "new")]
    with pytest.raises(ValueError, match="1 planned episodes have no record.*seed 2"):
        planned_records(doc, [rec(1, "new"), rec(2, "old")], tmp_path)


def test_floor_after_a_resume_with_fewer_seeds_equals_a_fresh_sweep(tmp_path):
    scenario = short_copy(tmp_path, "diurnal", 3600)
    verdict = {}
    for name, runs in (("resumed", (["--seeds", 4], ["--seeds", 2, "--resume"])), ("fresh", (["--seeds", 2],))):
        out = tmp_path / name
        for extra in runs:
            r = invoke("compare", scenario, "--planners", "greedy,random", "--out", out, "--workers", 1, "-q", *extra)
            assert r.exit_code == 0, r.output
        r = invoke("floor", out, "--candidates", "random", "--static", "greedy", "--json", tmp_path / f"{name}.json")
        assert r.exit_code == 1 and "CI low" in r.stdout, r.output
        verdict[name] = json.loads((tmp_path / f"{name}.json").read_text())
    assert len(list((tmp_path / "resumed" / "episodes").glob("*__4.json"))) == 2  # the stale seed is still there
    assert verdict["resumed"] == verdict["fresh"]
    unwritable = invoke("floor", tmp_path / "fresh", "--candidates", "random", "--static", "greedy",
                        "--json", scenario / "v.json")  # under a file: a traceback and exit 1 before
    assert unwritable.exit_code == 2 and "--json" in unwritable.output
    episode = next((tmp_path / "fresh" / "episodes").glob("*__random__1.json"))
    for garbage in ("garbage", "{}", "[1]"):  # not JSON, and JSON that is no record (a KeyError, exit 1, before)
        episode.write_text(garbage)
        corrupt = invoke("floor", tmp_path / "fresh", "--candidates", "random", "--static", "greedy")
        assert corrupt.exit_code == 2 and episode.name in corrupt.output, garbage
