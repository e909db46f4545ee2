"""Statistics of `collector-sim compare` against cases whose answer is known independently."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats as sps

from simulator.app.compare import stats


def test_bootstrap_ci_of_a_normal_sample_matches_the_analytic_interval():
    rng = np.random.default_rng(7)
    x = rng.normal(10.0, 2.0, size=400)
    lo, hi = stats.bootstrap_ci(x)
    half = 1.959964 * x.std(ddof=1) / np.sqrt(len(x))
    assert lo < x.mean() < hi
    assert lo == pytest.approx(x.mean() - half, abs=0.1 * half)
    assert hi == pytest.approx(x.mean() + half, abs=0.1 * half)


def test_percentile_bootstrap_equals_the_hand_computed_one_on_a_small_sample():
    # Every resample of (0, 1) with n = 2 is (0,0), (0,1), (1,0) or (1,1): the mean's bootstrap
    # distribution is 0, 1/2, 1 with probabilities 1/4, 1/2, 1/4, so the 95% percentile interval is [0, 1].
    lo, hi = stats.bootstrap_ci([0.0, 1.0], method="percentile")
    assert (lo, hi) == (0.0, 1.0)
    # Ten values, 80% interval: the 10th and 90th percentiles of the resampled means, computed here
    # with plain numpy resampling, agree with scipy's to within resampling noise.
    x = np.arange(10.0)
    rng = np.random.default_rng(1)
    means = x[rng.integers(0, len(x), size=(200_000, len(x)))].mean(axis=1)
    want = np.percentile(means, [10, 90])
    got = stats.bootstrap_ci(x, confidence=0.8, method="percentile", n_resamples=99_999)
    assert got == pytest.approx(tuple(want), abs=0.06)


def test_bootstrap_ci_covers_the_true_mean_about_95_percent_of_the_time():
    rng = np.random.default_rng(11)
    hits = 0
    trials = 200
    for _ in range(trials):
        lo, hi = stats.bootstrap_ci(rng.normal(3.0, 1.0, size=25), n_resamples=1999)
        hits += lo <= 3.0 <= hi
    assert 0.88 <= hits / trials <= 0.99


def test_bootstrap_is_reproducible_and_handles_degenerate_samples():
    x = [0.3, 0.9, 0.1, 0.5, 0.7]
    assert stats.bootstrap_ci(x) == stats.bootstrap_ci(list(x))
    assert stats.bootstrap_ci([4.0, 4.0, 4.0]) == (4.0, 4.0)
    assert stats.bootstrap_ci([4.0]) == (None, None)
    d = stats.describe([])
    assert d["n"] == 0 and d["mean"] is None


def test_describe_mean_median_and_iqm():
    x = [1.0, 2.0, 3.0, 4.0, 100.0, 5.0, 6.0, 7.0]
    d = stats.describe(x)
    assert d["mean"] == pytest.approx(np.mean(x))
    assert d["median"] == pytest.approx(4.5)
    # IQM of 8 values: drop the 2 lowest and the 2 highest, average the middle 4 (3, 4, 5, 6).
    assert d["iqm"] == pytest.approx(4.5)
    assert d["ci_low"] <= d["mean"] <= d["ci_high"]


def test_paired_difference_and_probability_of_improvement():
    cand = {1: 0.9, 2: 0.8, 3: 0.5, 4: 0.7, 5: 0.6}
    ref = {1: 0.8, 2: 0.8, 3: 0.6, 4: 0.6, 5: 0.5, 6: 0.99}  # seed 6 has no partner: left out
    up = stats.paired_difference(cand, ref, +1)
    diffs = [cand[s] - ref[s] for s in range(1, 6)]
    assert up["n_pairs"] == 5
    assert up["mean_diff"] == pytest.approx(np.mean(diffs))
    assert (up["wins"], up["ties"], up["losses"]) == (3, 1, 1)
    assert up["prob_improvement"] == pytest.approx((3 + 0.5) / 5)
    assert up["ci_low"] <= up["mean_diff"] <= up["ci_high"]
    assert up["poi_ci_low"] <= up["prob_improvement"] <= up["poi_ci_high"]
    assert up["wilcoxon_p"] == pytest.approx(sps.wilcoxon(diffs, zero_method="zsplit").pvalue)
    down = stats.paired_difference(cand, ref, -1)  # "lower is better": wins and losses swap
    assert (down["wins"], down["losses"]) == (1, 3)
    assert down["prob_improvement"] == pytest.approx(1 - up["prob_improvement"])
    assert stats.paired_difference({1: 1.0}, {2: 1.0}, +1)["n_pairs"] == 0


def test_wilson_interval_of_the_probability_of_improvement():
    # Textbook values: 8 successes in 10 at 95% -> [0.490, 0.943] (Wilson 1927; e.g. Newcombe 1998).
    lo, hi = stats.wilson_interval(0.8, 10)
    assert (round(lo, 3), round(hi, 3)) == (0.490, 0.943)
    for k, n in [(0, 7), (3, 7), (12, 20), (20, 20)]:
        ref = sps.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        assert stats.wilson_interval(k / n, n) == pytest.approx((ref.low, ref.high))
    lo, hi = stats.wilson_interval(1.0, 10)  # winning every seed is not certainty
    assert hi == pytest.approx(1.0) and 0.6 < lo < 0.8
    all_wins = stats.paired_difference({s: 1.0 for s in range(10)}, {s: 0.0 for s in range(10)}, +1)
    assert all_wins["prob_improvement"] == 1.0 and all_wins["poi_ci_low"] == pytest.approx(lo)


def test_best_planner_follows_the_metric_direction():
    def row(planner, ratio, energy):
        return {"scenario": "s", "planner": planner,
                "metrics": {"collection_ratio": {"mean": ratio}, "energy_used_j": {"mean": energy}}}

    summary = [row("a", 0.9, 50.0), row("b", 0.7, 10.0), row("c", None, None)]
    assert stats.best_planners(summary, "s", "collection_ratio") == {"a"}
    assert stats.best_planners(summary, "s", "energy_used_j") == {"b"}


# --- floating point: a statistic and its bounds (issue #14) -----------------------------------------


@pytest.mark.parametrize("v", [1986546.503, 0.1, 100669.437, -3.3, 1e-300])
@pytest.mark.parametrize("n", [2, 3, 10, 30])
def test_a_constant_sample_has_its_value_as_mean_and_interval(v, n):
    d = stats.describe([v] * n)
    assert d["mean"] == d["median"] == d["iqm"] == d["ci_low"] == d["ci_high"] == v


def test_the_issue_mean_is_off_by_round_off_and_describe_corrects_it():
    assert np.array([1986546.503] * 3).mean() - 1986546.503 == pytest.approx(-2.3e-10, rel=0.05)
    assert stats.describe([1986546.503] * 3)["mean"] == 1986546.503


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

SAMPLES = st.lists(st.floats(min_value=-1e9, max_value=1e9), min_size=2, max_size=12) | st.builds(
    lambda v, n, k: [v] * n + [np.nextafter(v, np.inf)] * k, st.floats(-1e9, 1e9), st.integers(2, 8), st.integers(0, 2))


@settings(max_examples=25, deadline=None)
@given(SAMPLES)
def test_every_statistic_lies_in_its_sample_and_inside_its_interval(x):
    d = stats.describe(x)
    assert min(x) <= d["mean"] <= max(x) and min(x) <= d["iqm"] <= max(x)
    assert d["ci_low"] <= d["mean"] <= d["ci_high"]


@settings(max_examples=25, deadline=None)
@given(SAMPLES, st.sampled_from([+1, -1]))
def test_a_paired_difference_lies_inside_its_intervals(x, direction):
    ref = {s: 0.5 * v for s, v in enumerate(x)}
    p = stats.paired_difference({s: v for s, v in enumerate(x)}, ref, direction)
    assert p["ci_low"] <= p["mean_diff"] <= p["ci_high"]
    assert p["poi_ci_low"] <= p["prob_improvement"] <= p["poi_ci_high"]
    assert p["wins"] + p["ties"] + p["losses"] == p["n_pairs"] == len(x)


def test_differences_below_round_off_are_ties():
    cand = {s: 0.1 + 0.2 for s in range(5)}  # 0.30000000000000004
    p = stats.paired_difference(cand, {s: 0.3 for s in range(5)}, +1)
    assert (p["wins"], p["ties"], p["losses"]) == (0, 5, 0)
    assert p["mean_diff"] == p["ci_low"] == p["ci_high"] == 0.0 and p["prob_improvement"] == 0.5
    const = stats.paired_difference({s: 1986546.503 for s in range(3)}, {s: 1986540.0 for s in range(3)}, -1)
    assert const["ci_low"] <= const["mean_diff"] <= const["ci_high"] and const["losses"] == 3


@pytest.mark.parametrize("n", [1, 2, 3, 7, 10, 30, 1000])
def test_the_wilson_interval_contains_an_observed_share_of_0_or_1(n):
    for p in (0.0, 1.0, 0.5):
        lo, hi = stats.wilson_interval(p, n)
        assert 0.0 <= lo <= p <= hi <= 1.0


def test_enclose_orders_and_widens_an_interval():
    assert stats.enclose(1.0, 2.0, 1.5) == (1.0, 2.0)
    assert stats.enclose(2.0, 2.0, 2.0 - 1e-10) == (2.0 - 1e-10, 2.0)
    assert stats.enclose(3.0, 1.0, 4.0) == (1.0, 4.0)
    assert stats.enclose(None, 1.0, 0.5) == (None, 1.0)


def test_geometric_mean_interval_is_a_t_interval_on_the_logarithms():
    mean, low, high = stats.geometric_mean_interval([2.0, 8.0])
    assert mean == pytest.approx(4.0)
    half = 12.706204736 * np.log(4.0) / np.sqrt(2) / np.sqrt(2)  # t(0.975, 1) * sd(log) / sqrt(n)
    assert (low, high) == pytest.approx((4.0 * np.exp(-half), 4.0 * np.exp(half)))
    assert stats.geometric_mean_interval([3.0]) == (pytest.approx(3.0), None, None)
