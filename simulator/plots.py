"""Episode pictures: the trajectory over the grid and the buffers/battery timeline.

Grid plots have axis labels, integer ticks (one per cell up to 25 cells), the start (white star)
and end (black ring) markers drawn above the safe-spot squares, and relay markers sized by the
data collected from them with a size legend. The path is coloured by time and fades with age
(older segments lighter); an episode longer than 6 h is drawn as small multiples of 6 h windows
(up to four; beyond 24 h, four equal windows), each window's relays sized by what it collected.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.colors import Normalize  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.ticker import MultipleLocator  # noqa: E402
import numpy as np  # noqa: E402

from simulator.atomic import atomic_path  # noqa: E402
from simulator.model import Simulation  # noqa: E402

WINDOW_S = 6 * 3600.0  # small multiples for episodes longer than this
MAX_PANELS = 4
CMAP = "viridis"
SIZE_MIN, SIZE_MAX = 30.0, 420.0  # relay marker area (points^2): nothing collected .. the largest amount


def _save(fig, path: Path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)


def _nice(value: float) -> float:
    """``value`` rounded down to 1, 2 or 5 times a power of ten."""
    if value <= 0:
        return 0.0
    exp = 10 ** math.floor(math.log10(value))
    return max(m * exp for m in (1, 2, 5) if m * exp <= value)


def _marker_size(bits: np.ndarray, ref_bits: float) -> np.ndarray:
    bits = np.asarray(bits, dtype=float)
    return SIZE_MIN + (SIZE_MAX - SIZE_MIN) * (bits / ref_bits if ref_bits > 0 else 0 * bits)


def _grid_axes(ax, m: int) -> None:
    ax.set_xlim(-0.5, m - 0.5)
    ax.set_ylim(-0.5, m - 0.5)
    ax.set_aspect("equal")
    major = 1 if m <= 25 else 5 if m <= 100 else 10 * math.ceil(m / 100)
    ax.xaxis.set_major_locator(MultipleLocator(major))
    ax.yaxis.set_major_locator(MultipleLocator(major))
    ax.set_xticks(np.arange(-0.5, m, 1), minor=True)
    ax.set_yticks(np.arange(-0.5, m, 1), minor=True)
    ax.tick_params(which="minor", length=0)
    ax.tick_params(which="major", labelsize=6.5 if m > 12 else 8)
    ax.grid(which="minor", color="0.92", linewidth=0.5)
    ax.set_xlabel("x (cell, east)")
    ax.set_ylabel("y (cell, north)")


def _path(sim: Simulation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions from the start (x, y) and the time each position was reached."""
    start = sim.scenario.mobile.start
    t = sim.trace
    xs = np.array([start[0], *t.x], dtype=float)
    ys = np.array([start[1], *t.y], dtype=float)
    ts = np.array([0.0, *t.time_s], dtype=float)
    return xs, ys, ts


def _collected_between(sim: Simulation, t0: float, t1: float) -> np.ndarray:
    t = sim.trace
    out = np.zeros(sim.bank.count, dtype=np.int64)
    for ts, bits, relay in zip(t.time_s, t.bits, t.relay):
        if bits and t0 < ts <= t1 and relay >= 0:
            out[relay] += bits
    return out


def _draw_path(ax, sim: Simulation, t0: float, t1: float) -> LineCollection | None:
    """The path of (t0, t1], coloured by time in the window; older segments fainter and thinner."""
    xs, ys, ts = _path(sim)
    sel = np.flatnonzero((ts[1:] > t0) & (ts[1:] <= t1))
    sel = sel[(xs[sel] != xs[sel + 1]) | (ys[sel] != ys[sel + 1])]  # moves only
    if not len(sel):
        return None
    segments = np.stack([np.column_stack([xs[sel], ys[sel]]), np.column_stack([xs[sel + 1], ys[sel + 1]])], axis=1)
    age = (ts[sel + 1] - t0) / max(t1 - t0, 1e-9)  # 0 = the window's start, 1 = its end
    norm = Normalize(0.0, (t1 - t0) / 3600.0)
    colours = plt.get_cmap(CMAP)(norm((ts[sel + 1] - t0) / 3600.0))
    colours[:, 3] = 0.12 + 0.78 * age**1.5
    path = LineCollection(segments, colors=colours, linewidths=0.6 + 1.4 * age, capstyle="round", zorder=2)
    ax.add_collection(path)
    return path


def _draw_world(ax, sim: Simulation, collected: np.ndarray, ref_bits: float, end: tuple | None) -> None:
    cells = sim.relay_cells
    ax.scatter(cells[:, 0], cells[:, 1], s=_marker_size(collected, ref_bits), color="tab:orange", edgecolor="k",
               linewidth=0.8, alpha=0.85, zorder=3)
    for k, (x, y) in enumerate(cells.tolist()):
        ax.annotate(str(k), (x, y), ha="center", va="center", fontsize=7, zorder=4)
    safe = np.array(sim.scenario.safe_spots)
    ax.scatter(safe[:, 0], safe[:, 1], marker="s", s=90, color="tab:green", alpha=0.55, edgecolor="darkgreen", zorder=2.5)
    start = sim.scenario.mobile.start
    ax.scatter([start[0]], [start[1]], marker="*", s=170, color="white", edgecolor="k", linewidth=1.0, zorder=6)
    if end is not None:
        ax.scatter([end[0]], [end[1]], marker="o", s=260, facecolor="none", edgecolor="k", linewidth=1.8, zorder=6.5)


def _legend_handles(ref_bits: float, what: str, end: str = "end") -> list:
    handles = [
        Line2D([], [], marker="*", linestyle="", markersize=11, markerfacecolor="white", markeredgecolor="k", label="start"),
        Line2D([], [], marker="o", linestyle="", markersize=11, markerfacecolor="none", markeredgecolor="k",
               markeredgewidth=1.8, label=end),
        Line2D([], [], marker="s", linestyle="", markersize=8, markerfacecolor="tab:green", alpha=0.55,
               markeredgecolor="darkgreen", label="safe spot"),
    ]
    top = _nice(ref_bits)
    values = [top, top / 2, top / 5] if top > 0 else []
    handles.append(Line2D([], [], linestyle="", label=f"relays, size = {what}:"))
    for v in [*dict.fromkeys(values), 0.0]:
        handles.append(Line2D([], [], marker="o", linestyle="", markersize=math.sqrt(float(_marker_size(v, ref_bits))),
                              markerfacecolor="tab:orange", alpha=0.85, markeredgecolor="k", label=f"{v / 1e6:.3g} Mbit" if v else "nothing collected"))
    return handles


def draw_trajectory(ax, sim: Simulation, title: str | None = None, window: tuple[float, float] | None = None,
                    ref_bits: float | None = None, legend: bool = True) -> LineCollection | None:
    """One grid panel: the path of ``window`` (default the whole episode) and the relays sized by
    the data collected in it (``ref_bits``: the amount drawn at full size, default the largest)."""
    end_t = float(sim.end_time_s if sim.end_time_s is not None else sim.env.now)
    t0, t1 = window or (0.0, end_t)
    _grid_axes(ax, sim.grid)
    path = _draw_path(ax, sim, t0, t1)
    collected = sim.bank.collected_bits if window is None else _collected_between(sim, t0, t1)
    ref = float(collected.max()) if ref_bits is None else ref_bits
    xs, ys, ts = _path(sim)
    last = np.flatnonzero(ts <= t1)
    end = (xs[last[-1]], ys[last[-1]]) if len(last) else None
    _draw_world(ax, sim, collected, ref, end)
    ax.set_title(title or f"{sim.scenario.name}: trajectory", fontsize=10)
    if legend:
        ax.legend(handles=_legend_handles(ref, "data collected"), loc="upper left", bbox_to_anchor=(1.01, 1.0),
                  fontsize=7, borderaxespad=0.0, labelspacing=1.0, frameon=False)
    if path is not None and legend:
        sm = plt.cm.ScalarMappable(cmap=CMAP, norm=Normalize(0, max(t1 - max(t0, 0.0), 1e-9) / 3600.0))
        ax.figure.colorbar(sm, ax=ax, label="time (h); older segments fainter", shrink=0.6, pad=0.1,
                           location="bottom", aspect=40)
    return path


def windows(end_s: float) -> list[tuple[float, float]]:
    """The small multiples' windows: 6 h each (at most four), or four equal ones past 24 h."""
    if end_s <= WINDOW_S:
        return [(0.0, end_s)]
    width = WINDOW_S if end_s <= MAX_PANELS * WINDOW_S else end_s / MAX_PANELS
    n = math.ceil(end_s / width - 1e-9)
    return [(i * width, min(end_s, (i + 1) * width)) for i in range(n)]


def _hours(t: float) -> str:
    t = max(t, 0.0)
    return f"{int(t // 3600):02d}:{int(t % 3600 // 60):02d}"


def plot_trajectory(sim: Simulation, path: Path, title: str | None = None) -> None:
    end_t = float(sim.end_time_s if sim.end_time_s is not None else sim.env.now)
    spans = windows(end_t)
    if len(spans) == 1:
        fig, ax = plt.subplots(figsize=(8.0, 6.5))
        draw_trajectory(ax, sim, title)
        _save(fig, path)
        return
    per = [_collected_between(sim, t0, t1) for t0, t1 in spans]
    ref = float(max(p.max() for p in per))
    cols = 2
    rows = math.ceil(len(spans) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(11.0, 5.0 * rows + 1.0), squeeze=False, layout="constrained")
    for ax, (t0, t1) in zip(axes.flat, spans):
        draw_trajectory(ax, sim, f"{_hours(t0)}-{_hours(t1)}", window=(t0, t1), ref_bits=ref, legend=False)
    for ax in list(axes.flat)[len(spans):]:
        ax.set_visible(False)
    width = (spans[0][1] - spans[0][0]) / 3600.0
    fig.suptitle(title or f"{sim.scenario.name}: trajectory in {width:g} h windows", fontsize=12)
    fig.legend(handles=_legend_handles(ref, "data collected in the window", "position at the window's end"),
               loc="outside right center", fontsize=8, labelspacing=1.2, frameon=False)
    sm = plt.cm.ScalarMappable(cmap=CMAP, norm=Normalize(0, width))
    fig.colorbar(sm, ax=axes, label="time in the window (h); older segments fainter",
                 location="bottom", shrink=0.5, aspect=45)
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
