"""The report's pictures as PNG bytes (matplotlib, Agg): bar charts with CIs per metric, buffered
data over time and visits per relay per scenario. Trajectories are drawn by the workers
(``simulator.plots.draw_trajectory``) on each scenario x planner's first seed."""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from simulator.app.compare import display  # noqa: E402
from simulator.app.compare.stats import DIRECTION, group  # noqa: E402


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
    colors = _colors(planners)
    width = 0.8 / max(1, len(planners))
    fig, ax = plt.subplots(figsize=(max(5.0, 1.2 + 1.3 * len(scenarios) * max(1, len(planners)) * 0.45), 3.6))
    by = {(s["scenario"], s["planner"]): s for s in summary}
    for j, pl in enumerate(planners):
        xs, ys, lo, hi = [], [], [], []
        for i, sc in enumerate(scenarios):
            d = by[(sc, pl)]["metrics"][metric]
            x = i - 0.4 + width * (j + 0.5)
            if d["mean"] is None:
                ax.text(x, 0, "failed", rotation=90, ha="center", va="bottom", fontsize=7, color="tab:red")
                continue
            m = d["mean"] * k
            xs.append(x)
            ys.append(m)
            lo.append(m - (d["ci_low"] * k if d["ci_low"] is not None else m))
            hi.append((d["ci_high"] * k if d["ci_high"] is not None else m) - m)
        if xs:
            ax.bar(xs, ys, width=width * 0.92, color=colors[pl], yerr=[lo, hi], capsize=3, error_kw={"linewidth": 0.9})
    ax.set_xticks(range(len(scenarios)), scenarios)
    _legend(ax, planners, colors)
    better = "higher" if DIRECTION.get(metric, 1) > 0 else "lower"
    name = "depletion rate (share of episodes)" if metric == "depleted" else display.label(metric)
    ax.set_ylabel(name)
    ax.set_title(f"{name}: mean and 95% bootstrap CI ({better} is better)", fontsize=10)
    ax.grid(axis="y", color="0.9")
    ax.set_axisbelow(True)
    return _png(fig)


def _legend(ax, planners: list[str], colors: dict[str, str]) -> None:
    handles = [Patch(color=colors[p], label=p) for p in planners]
    ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)


def buffered_over_time(records: list[dict], scenario: str, planners: list[str]) -> bytes:
    colors = _colors(planners)
    groups = group(records)
    fig, ax = plt.subplots(figsize=(8, 3.6))
    for pl in planners:
        ok = [r for r in groups.get((scenario, pl), []) if r["status"] == "ok"]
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
    colors = _colors(planners)
    groups = group(records)
    fig, ax = plt.subplots(figsize=(8, 3.4))
    width = 0.8 / max(1, len(planners))
    n_relays = 0
    for j, pl in enumerate(planners):
        ok = [r for r in groups.get((scenario, pl), []) if r["status"] == "ok"]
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
