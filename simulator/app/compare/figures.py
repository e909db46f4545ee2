"""The report's pictures as PNG bytes (matplotlib, Agg): bar charts with CIs per metric, buffered
data over time and visits per relay per scenario. Trajectories are drawn by the workers
(``simulator.plots.draw_trajectory``) on each scenario x planner's first seed.

A chart with nothing on it (every bar 0, no planner with a value, no buffered data, no relay
visited) is not drawn: the function raises ``Empty`` with the sentence the report shows instead. Any other exception is a figure that could
not be drawn; the report notes it and carries on.
"""

from __future__ import annotations

import io
import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from simulator.app.compare import display  # noqa: E402
from simulator.app.compare.stats import DIRECTION, group  # noqa: E402


class Empty(Exception):
    """Nothing to draw; ``str(e)`` is the sentence that replaces the chart."""


def _finite(v) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


def error_bar(mean: float, lo: float | None, hi: float | None) -> tuple[float, float]:
    """Lengths below and above ``mean`` of the interval ``[lo, hi]``: never negative (a CI that
    misses its mean by round-off, or not at all, gets a zero-length side), 0 without a bound."""
    lo, hi = _finite(lo), _finite(hi)
    return (max(0.0, mean - lo) if lo is not None else 0.0, max(0.0, hi - mean) if hi is not None else 0.0)


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def _colors(planners: list[str]) -> dict[str, str]:
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    return {p: cycle[i % len(cycle)] for i, p in enumerate(planners)}


def metric_bars(summary: list[dict], scenarios: list[str], planners: list[str], metric: str) -> bytes:
    k = display.scale(metric)
    name = "depletion rate (share of episodes)" if metric == "depleted" else display.label(metric)
    by = {(s["scenario"], s["planner"]): s for s in summary}
    bars = {}  # (i, j) -> (height, below, above), scaled
    for i, sc in enumerate(scenarios):
        for j, pl in enumerate(planners):
            d = (by.get((sc, pl)) or {}).get("metrics", {}).get(metric) or {}
            m = _finite(d.get("mean"))
            if m is not None:
                lo, hi = (_finite(d.get(b)) for b in ("ci_low", "ci_high"))
                bars[i, j] = (m * k, *error_bar(m * k, lo * k if lo is not None else None, hi * k if hi is not None else None))
    if not bars:
        raise Empty(f"No {display.label(metric)} chart: no planner has a value in any scenario "
                    "(no successful episode, or none with this metric).")
    if all(v == 0 for bar in bars.values() for v in bar):
        raise Empty(f"No {display.label(metric)} chart: 0 for every planner in every scenario.")
    colors = _colors(planners)
    width = 0.8 / max(1, len(planners))
    fig, ax = plt.subplots(figsize=(max(5.0, 1.2 + 1.3 * len(scenarios) * max(1, len(planners)) * 0.45), 3.6))
    for j, pl in enumerate(planners):
        xs = {i: i - 0.4 + width * (j + 0.5) for i in range(len(scenarios))}
        mine = [(xs[i], *bars[i, jj]) for (i, jj) in sorted(bars) if jj == j]
        for i in range(len(scenarios)):
            if (i, j) not in bars:  # no successful episode, or none with a value (a latency without deliveries)
                why = "no value" if (by.get((scenarios[i], pl)) or {}).get("n_ok") else "failed"
                ax.text(xs[i], 0, why, rotation=90, ha="center", va="bottom", fontsize=7, color="tab:red")
        if mine:
            x, y, below, above = (list(c) for c in zip(*mine))
            ax.bar(x, y, width=width * 0.92, color=colors[pl], yerr=[below, above], capsize=3, error_kw={"linewidth": 0.9})
    ax.set_xticks(range(len(scenarios)), scenarios)
    ax.set_xlim(-0.5, len(scenarios) - 0.5)  # every slot shown, also one holding only a "failed" label
    _legend(ax, planners, colors)
    better = "higher" if DIRECTION.get(metric, 1) > 0 else "lower"
    ax.set_ylabel(name)
    ax.set_title(f"{name}: mean and 95% bootstrap CI ({better} is better)", fontsize=10)
    ax.grid(axis="y", color="0.9")
    ax.set_axisbelow(True)
    return _png(fig)


def _legend(ax, planners: list[str], colors: dict[str, str]) -> None:
    handles = [Patch(color=colors[p], label=p) for p in planners]
    ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)


def buffered_over_time(records: list[dict], scenario: str, planners: list[str]) -> bytes:
    groups = group(records)
    ok_by = {pl: [r for r in groups.get((scenario, pl), []) if r["status"] == "ok"] for pl in planners}
    if not any(ok_by.values()):
        raise Empty(f"No buffered-data chart for {scenario}: no successful episode.")
    if all(not any(r["buffered"]["bits"]) for ok in ok_by.values() for r in ok):
        raise Empty(f"No buffered-data chart for {scenario}: the relay buffers stayed empty in every episode.")
    colors = _colors(planners)
    fig, ax = plt.subplots(figsize=(8, 3.6))
    for pl in planners:
        ok = ok_by[pl]
        if not ok:
            continue
        t = np.asarray(ok[0]["buffered"]["t_s"]) / 3600.0
        b = np.vstack([r["buffered"]["bits"] for r in ok]) / 1e6
        ax.plot(t, b.mean(axis=0), color=colors[pl], label=f"{pl} (mean of {len(ok)})", linewidth=1.2)
        if len(ok) > 1:
            q1, q3 = np.percentile(b, [25, 75], axis=0)
            ax.fill_between(t, q1, q3, color=colors[pl], alpha=0.18, linewidth=0)
    ax.set_xlabel("time (h)")
    ax.set_ylabel("buffered in relays (Mbit)")
    ax.set_title(f"{scenario}: data waiting in relay buffers (mean, band: interquartile range)", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(color="0.92")
    return _png(fig)


def visits_per_relay(records: list[dict], scenario: str, planners: list[str]) -> bytes:
    groups = group(records)
    ok_by = {pl: [r for r in groups.get((scenario, pl), []) if r["status"] == "ok"] for pl in planners}
    if not any(ok_by.values()):
        raise Empty(f"No visits chart for {scenario}: no successful episode.")
    if all(not rel["visits"] for ok in ok_by.values() for r in ok for rel in r["relays"]):
        raise Empty(f"No visits chart for {scenario}: no planner visited a relay in any episode.")
    colors = _colors(planners)
    fig, ax = plt.subplots(figsize=(8, 3.4))
    width = 0.8 / max(1, len(planners))
    n_relays = 0
    for j, pl in enumerate(planners):
        ok = ok_by[pl]
        if not ok:
            continue
        k = max(len(r["relays"]) for r in ok)
        n_relays = max(n_relays, k)
        visits = np.zeros((len(ok), k))
        for i, r in enumerate(ok):
            for rel in r["relays"]:
                visits[i, rel["id"]] = rel["visits"]
        ax.bar(np.arange(k) - 0.4 + width * (j + 0.5), visits.mean(axis=0), width=width * 0.92, color=colors[pl])
    ax.set_xticks(range(n_relays))
    ax.set_xlabel("relay id")
    ax.set_ylabel("visits (mean over seeds)")
    ax.set_title(f"{scenario}: visits per relay", fontsize=10)
    _legend(ax, planners, colors)
    ax.grid(axis="y", color="0.9")
    ax.set_axisbelow(True)
    return _png(fig)
