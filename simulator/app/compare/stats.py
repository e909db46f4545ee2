"""Statistics of a sweep: per scenario x planner summaries and paired differences to a reference.

- mean, median and IQM (interquartile mean: ``scipy.stats.trim_mean(x, 0.25)``, the mean of the
  middle 50%; robust like the median, efficient like the mean - Agarwal et al., NeurIPS 2021);
- 95% bootstrap confidence interval of the mean, ``scipy.stats.bootstrap`` (BCa, 9999 resamples,
  a fixed seed so every run of the same sweep reports the same interval; percentile method when BCa
  is undefined);
- paired differences: per seed, planner minus reference on the same seed; mean difference with
  its bootstrap CI, and the probability of improvement, the share of seeds on which the planner
  does better than the reference (ties count one half), with a Wilson score interval (a bootstrap
  interval collapses to [1, 1] when a planner wins every seed, which overstates 10 seeds).

Floating point: the mean of n equal floats can come out an ulp beside them
(``np.mean([1986546.503] * 3)`` is 2.3e-10 below), so every statistic is kept inside its sample's
range and every interval is widened to contain its statistic (``enclose``): downstream, ``lo <=
value <= hi`` holds exactly. Paired differences smaller than round-off of the values compared
(``TIE_REL``) are ties, so wins/ties/losses, the mean difference and its CI agree.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from scipy import stats

from simulator.metrics import HEADLINE

CONFIDENCE = 0.95
N_RESAMPLES = 9999
BOOTSTRAP_SEED = 20_240_601
# +1: larger is better; -1: smaller is better.
DIRECTION = {
    "collection_ratio": +1,
    "bits_per_joule": +1,
    "energy_used_j": -1,
    "data_dropped_bits": -1,
    "latency_mean_s": -1,
    "latency_p95_s": -1,
    "depleted": -1,
}
assert set(DIRECTION) == set(HEADLINE)
# Two values closer than this (relative, and absolute near 0) are equal: ties in paired
# differences, ties for the best mean.
TIE_REL = 1e-12
TIE_ABS = 1e-12


def _f(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def same(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=TIE_REL, abs_tol=TIE_ABS)


def within(value: float | None, x: np.ndarray) -> float | None:
    """``value`` clipped to the range of ``x`` (a mean or trimmed mean cannot leave it but for round-off)."""
    if value is None or not len(x):
        return value
    return float(min(max(value, float(x.min())), float(x.max())))


def enclose(lo: float | None, hi: float | None, value: float | None) -> tuple[float | None, float | None]:
    """The interval ``[lo, hi]`` ordered and widened to contain ``value`` (no-op when it already does)."""
    if lo is None or hi is None:
        return lo, hi
    lo, hi = min(lo, hi), max(lo, hi)
    if value is None:
        return lo, hi
    return min(lo, value), max(hi, value)


def bootstrap_ci(
    values, statistic=np.mean, *, confidence: float = CONFIDENCE, n_resamples: int = N_RESAMPLES,
    seed: int = BOOTSTRAP_SEED, method: str = "BCa",
) -> tuple[float | None, float | None]:
    """Bootstrap CI of ``statistic`` over ``values`` with a fixed seed; (v, v) for constant data,
    (None, None) below two values."""
    x = np.asarray(values, dtype=float)
    if len(x) < 2:
        return None, None
    if np.all(x == x[0]):
        return float(x[0]), float(x[0])
    for m in dict.fromkeys([method, "percentile"]):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            kw = dict(confidence_level=confidence, n_resamples=n_resamples, method=m, vectorized=True, axis=-1)
            try:
                res = stats.bootstrap((x,), statistic, rng=np.random.default_rng(seed), **kw)
            except TypeError:  # scipy < 1.15 spells it random_state
                res = stats.bootstrap((x,), statistic, random_state=np.random.default_rng(seed), **kw)
        lo, hi = _f(res.confidence_interval.low), _f(res.confidence_interval.high)
        if lo is not None and hi is not None:
            return lo, hi
    return None, None


def wilson_interval(p: float, n: int, confidence: float = CONFIDENCE) -> tuple[float | None, float | None]:
    """Wilson score interval of a proportion ``p`` observed over ``n`` trials (ties as half wins
    make ``p * n`` fractional; the formula does not need an integer count)."""
    if n < 1:
        return None, None
    z = float(stats.norm.ppf(0.5 + confidence / 2))
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # At p = 0 or 1 the bound equals p only up to round-off: keep p inside.
    return enclose(max(0.0, centre - half), min(1.0, centre + half), p)


def geometric_mean_interval(values, confidence: float = CONFIDENCE) -> tuple[float, float | None, float | None]:
    """Geometric mean of positive ratios and its Student's t interval on their logarithms (a run
    slowed by a factor: the noise is multiplicative); no interval below two values."""
    logs = np.log(np.asarray(values, dtype=float))
    mean = float(np.exp(logs.mean()))
    if len(logs) < 2:
        return mean, None, None
    half = stats.t.ppf(0.5 + confidence / 2, len(logs) - 1) * logs.std(ddof=1) / np.sqrt(len(logs))
    return mean, float(np.exp(logs.mean() - half)), float(np.exp(logs.mean() + half))


def iqm(values) -> float | None:
    x = np.asarray(values, dtype=float)
    return within(_f(stats.trim_mean(x, 0.25)), x) if len(x) else None


def describe(values) -> dict:
    x = np.asarray(values, dtype=float)
    if len(x) == 0:
        return {"n": 0, "mean": None, "median": None, "iqm": None, "ci_low": None, "ci_high": None}
    mean = within(_f(x.mean()), x)
    lo, hi = enclose(*bootstrap_ci(x), mean)
    return {"n": int(len(x)), "mean": mean, "median": _f(np.median(x)), "iqm": iqm(x), "ci_low": lo, "ci_high": hi}


def ok_values(records: list[dict], metric: str) -> dict[int, float]:
    """seed -> value over the successful episodes of one scenario x planner that have the metric
    (a latency is null when an episode delivered nothing)."""
    return {
        r["seed"]: float(r["metrics"][metric])
        for r in records
        if r["status"] == "ok" and r["metrics"].get(metric) is not None
    }


def paired_difference(candidate: dict[int, float], reference: dict[int, float], direction: int) -> dict:
    seeds = sorted(set(candidate) & set(reference))
    d = np.array([0.0 if same(candidate[s], reference[s]) else candidate[s] - reference[s] for s in seeds], dtype=float)
    out = {"n_pairs": len(seeds), "mean_diff": None, "ci_low": None, "ci_high": None,
           "prob_improvement": None, "poi_ci_low": None, "poi_ci_high": None,
           "wins": 0, "ties": 0, "losses": 0, "wilcoxon_p": None}
    if not seeds:
        return out
    signed = direction * d
    score = np.where(signed > 0, 1.0, np.where(signed < 0, 0.0, 0.5))
    mean_diff = within(_f(d.mean()), d)
    lo, hi = enclose(*bootstrap_ci(d), mean_diff)
    plo, phi = wilson_interval(float(score.mean()), len(score))
    out.update(
        mean_diff=mean_diff, ci_low=lo, ci_high=hi,
        prob_improvement=_f(score.mean()), poi_ci_low=plo, poi_ci_high=phi,
        wins=int((signed > 0).sum()), ties=int((signed == 0).sum()), losses=int((signed < 0).sum()),
    )
    if np.any(d != 0) and len(d) >= 2:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                out["wilcoxon_p"] = _f(stats.wilcoxon(d, zero_method="zsplit").pvalue)
            except ValueError:
                pass
    return out


def group(records: list[dict]) -> dict[tuple[str, str], list[dict]]:
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in records:
        groups.setdefault((r["scenario"], r["planner"]), []).append(r)
    return groups


def summarize(records: list[dict], scenarios: list[str], planners: list[str], metrics=HEADLINE) -> list[dict]:
    groups = group(records)
    rows = []
    for sc in scenarios:
        for pl in planners:
            rs = groups.get((sc, pl), [])
            failed = [r for r in rs if r["status"] != "ok"]
            rows.append({
                "scenario": sc, "planner": pl, "n_episodes": len(rs), "n_ok": len(rs) - len(failed),
                "n_failed": len(failed),
                "errors": sorted({r["error"] for r in failed}),
                "metrics": {m: describe(list(ok_values(rs, m).values())) for m in metrics},
            })
    return rows


def paired(records: list[dict], scenarios: list[str], planners: list[str], reference: str, metrics=HEADLINE) -> list[dict]:
    groups = group(records)
    rows = []
    for sc in scenarios:
        ref = groups.get((sc, reference), [])
        for pl in planners:
            if pl == reference:
                continue
            cand = groups.get((sc, pl), [])
            for m in metrics:
                rows.append({"scenario": sc, "planner": pl, "reference": reference, "metric": m,
                             "better": "higher" if DIRECTION[m] > 0 else "lower",
                             **paired_difference(ok_values(cand, m), ok_values(ref, m), DIRECTION[m])})
    return rows


def best_planners(summary: list[dict], scenario: str, metric: str) -> set[str]:
    """The planner(s) with the best mean of ``metric`` in ``scenario`` (ties share the mark)."""
    means = {r["planner"]: r["metrics"][metric]["mean"] for r in summary if r["scenario"] == scenario}
    means = {p: v for p, v in means.items() if v is not None and math.isfinite(v)}
    if not means:
        return set()
    best = (max if DIRECTION[metric] > 0 else min)(means.values())
    return {p for p, v in means.items() if same(v, best)}


def marked_best(summary: list[dict], scenario: str, metric: str) -> set[str]:
    """The planners a report marks best: ``best_planners`` when that singles some out, nobody when
    every planner with a value shares the best mean (a star on every row says nothing)."""
    best = best_planners(summary, scenario, metric)
    valued = {r["planner"] for r in summary if r["scenario"] == scenario
              and r["metrics"][metric]["mean"] is not None and math.isfinite(r["metrics"][metric]["mean"])}
    return best if best != valued else set()
