"""How the headline metrics are shown: label, unit scale and digits (tables and figures), and the
text of a report cell (a mean with its CI, a count, a signed difference). None, NaN and infinity
show as "–" or "failed", never raise."""

from __future__ import annotations

import math

# metric -> (label, scale applied to the raw value, digits)
SHOWN = {
    "collection_ratio": ("collection ratio", 1.0, 4),
    "bits_per_joule": ("bits per joule", 1.0, 2),
    "energy_used_j": ("energy used (kJ)", 1e-3, 1),
    "data_dropped_bits": ("data dropped (Mbit)", 1e-6, 3),
    "latency_mean_s": ("latency mean (s)", 1.0, 1),
    "latency_p95_s": ("latency p95 (s)", 1.0, 1),
    "depleted": ("depletion failures", 1.0, 0),
}


def label(metric: str) -> str:
    return SHOWN.get(metric, (metric, 1.0, 3))[0]


def scale(metric: str) -> float:
    return SHOWN.get(metric, (metric, 1.0, 3))[1]


def fmt(metric: str, value: float | None, digits: int | None = None) -> str:
    if value is None:
        return "–"
    _, k, nd = SHOWN.get(metric, (metric, 1.0, 3))
    return f"{value * k:,.{nd if digits is None else digits}f}"


def finite(v) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v)


def with_ci(metric: str, d: dict) -> str:
    """``mean [ci_low, ci_high]``; the interval widened to contain the mean (round-off)."""
    from simulator.app.compare.stats import enclose

    if not finite(d["mean"]):
        return "failed"
    text = fmt(metric, d["mean"])
    lo, hi = enclose(d["ci_low"], d["ci_high"], d["mean"])
    if finite(lo) and finite(hi):
        text += f" [{fmt(metric, lo)}, {fmt(metric, hi)}]"
    return text


def count(d: dict) -> str:
    """A 0/1 metric as ``k/n`` episodes."""
    k = d["mean"] * d["n"] if finite(d["mean"]) and finite(d["n"]) else None
    return f"{round(k)}/{d['n']}" if finite(k) else "failed"


def signed(metric: str, v: float | None) -> str:
    if not finite(v):
        return "–"
    text = fmt(metric, v, None if metric != "depleted" else 2)
    return text if text.startswith("-") else "+" + text


def diff_with_ci(metric: str, p: dict) -> str:
    """A paired row's ``mean_diff [ci_low, ci_high]``, signed."""
    from simulator.app.compare.stats import enclose

    lo, hi = enclose(p["ci_low"], p["ci_high"], p["mean_diff"])
    text = signed(metric, p["mean_diff"])
    return text + f" [{signed(metric, lo)}, {signed(metric, hi)}]" if finite(lo) and finite(hi) else text


def share_with_ci(p: dict) -> str:
    """A paired row's probability of improvement with its Wilson interval."""
    from simulator.app.compare.stats import enclose

    v = p["prob_improvement"]
    lo, hi = enclose(p["poi_ci_low"], p["poi_ci_high"], v)
    text = f"{v:.2f}" if finite(v) else "–"
    return text + f" [{lo:.2f}, {hi:.2f}]" if finite(lo) and finite(hi) else text
