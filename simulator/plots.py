"""Episode pictures: the trajectory over the grid and the buffers/battery timeline."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
import numpy as np  # noqa: E402

from simulator.atomic import atomic_path  # noqa: E402
from simulator.model import Simulation  # noqa: E402


def _save(fig, path: Path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)


def draw_trajectory(ax, sim: Simulation, title: str | None = None) -> None:
    m = sim.grid
    t = sim.trace
    ax.set_xlim(-0.5, m - 0.5)
    ax.set_ylim(-0.5, m - 0.5)
    ax.set_aspect("equal")
    ax.set_xticks(np.arange(-0.5, m, 1), minor=True)
    ax.set_yticks(np.arange(-0.5, m, 1), minor=True)
    ax.grid(which="minor", color="0.92", linewidth=0.5)
    start = sim.scenario.mobile.start
    xs = np.array([start[0], *t.x], dtype=float)
    ys = np.array([start[1], *t.y], dtype=float)
    if len(xs) > 1:  # the path, coloured from start (dark) to end (light)
        segments = np.stack([np.column_stack([xs[:-1], ys[:-1]]), np.column_stack([xs[1:], ys[1:]])], axis=1)
        path = LineCollection(segments, cmap="viridis", linewidth=1.2, alpha=0.6, label="path (colour: time)")
        path.set_array(np.asarray(t.time_s, dtype=float) / 3600.0)
        ax.add_collection(path)
        ax.figure.colorbar(path, ax=ax, label="time (h)", shrink=0.6, pad=0.07, location="bottom", aspect=40)
    collected = sim.bank.collected_bits.astype(float)
    size = 40 + 400 * collected / collected.max() if collected.max() > 0 else np.full(len(collected), 40)
    cells = sim.relay_cells
    ax.scatter(cells[:, 0], cells[:, 1], s=size, color="tab:orange", edgecolor="k", zorder=3, label="relays (size: collected)")
    for k, (x, y) in enumerate(cells.tolist()):
        ax.annotate(str(k), (x, y), ha="center", va="center", fontsize=7, zorder=4)
    safe = np.array(sim.scenario.safe_spots)
    ax.scatter(safe[:, 0], safe[:, 1], marker="s", s=90, color="tab:green", edgecolor="k", zorder=3, label="safe spots")
    ax.scatter([start[0]], [start[1]], marker="*", s=120, color="k", zorder=5, label="start")
    ax.set_title(title or f"{sim.scenario.name}: trajectory")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, markerscale=0.6, borderaxespad=0.0)


def plot_trajectory(sim: Simulation, path: Path, title: str | None = None) -> None:
    fig, ax = plt.subplots(figsize=(8.0, 6.5))
    draw_trajectory(ax, sim, title)
    _save(fig, path)


def plot_timeline(sim: Simulation, path: Path) -> None:
    t = sim.trace
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    hours = np.asarray(t.time_s) / 3600.0
    if len(t):
        buffered = np.vstack(t.buffered) / 1e6
        for k in range(buffered.shape[1]):
            top.plot(hours, buffered[:, k], linewidth=0.8, label=f"relay {k}" if buffered.shape[1] <= 12 else None)
    top.set_ylabel("buffered (Mbit)")
    top.set_title(f"{sim.scenario.name}: relay buffers and battery")
    if 0 < sim.bank.count <= 12:
        top.legend(fontsize=7, ncol=4)
    bottom.plot(hours, np.asarray(t.energy_j) / 1e3, color="tab:red", linewidth=0.9)
    bottom.axhline(0, color="k", linewidth=0.5)
    bottom.set_ylabel("battery (kJ)")
    bottom.set_xlabel("time (h)")
    _save(fig, path)
