"""learning_curve.png: training return and greedy-evaluation metrics against steps."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from simulator import atomic  # noqa: E402


def _series(rows: list[dict], key: str) -> tuple[list[float], list[float]]:
    xs, ys = [], []
    for r in rows:
        v = r.get(key)
        if isinstance(v, (int, float)) and not (isinstance(v, float) and math.isnan(v)):
            xs.append(r["step"])
            ys.append(v)
    return xs, ys


def plot_learning_curve(rows: list[dict], path: Path) -> None:
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for ax, key, label in (
        (axes[0], "train_return", "training return (mean of last 20 episodes)"),
        (axes[0], "eval_return", "greedy evaluation return"),
        (axes[1], "eval_bits_per_joule", "evaluation bits per joule"),
        (axes[2], "eval_collection_ratio", "evaluation collection ratio"),
    ):
        xs, ys = _series(rows, key)
        if xs:
            ax.plot(xs, ys, marker="o", ms=3, label=label)
    for ax in axes:
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
        if not ax.lines:  # e.g. no evaluation scenario was given
            ax.text(0.5, 0.5, "nothing to plot yet", ha="center", va="center", transform=ax.transAxes)
    if axes[0].lines:
        axes[0].legend(fontsize=7)
    axes[1].set_title("bits per joule", fontsize=9)
    axes[2].set_title("collection ratio", fontsize=9)
    fig.tight_layout()
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
