"""replay.html: one self-contained page (data and code inline) that animates an episode.

Inputs are a run folder's ``trace.csv`` and ``metrics.json`` plus the scenario (``scenario.json``
in the folder, or given). The trace has no per-relay buffers, so they are rebuilt exactly: the
traffic is drawn up front from the scenario's seed and does not depend on the planner, so a fresh
``RelayBank`` fed the same arrivals and the trace's collections (time, relay, bits) goes through
the same buffers and drops as the episode did. The rebuilt totals are checked against metrics.json.

Frames: frame 0 is the start (t = 0), then one frame per trace row, then the episode's end
(``end_time_s``: the relays brought up to it, as for the metrics). Episodes longer than
``max_frames`` are decimated (docs/replay.md): every ``stride``-th row is kept, plus every
recharge row and the row before it, plus the last row; counters are cumulative, so every kept
frame shows them exactly. The path itself is never decimated: every row's cell is kept, one
letter per row (``encode_path``).
"""

from __future__ import annotations

import csv
import json
import math
import re
import warnings
from pathlib import Path

import numpy as np

from simulator import atomic
from simulator.budget import DEFAULT_LIMITS, Limits
from simulator.model import Simulation
from simulator.relays import RelayBank
from simulator.scenario import Scenario, ScenarioError, parse_scenario
from simulator.trace import TRACE_FIELDS, Trace
from simulator.traffic import TrafficPlan, build_traffic

CSV_TIME_TOLERANCE_S = 5e-4  # trace.csv writes times to the millisecond
MAX_FRAMES = 20_000  # frames in a page at most (a day of 10 s slots is 8,640)
VALUE_BUDGET = 800_000  # numbers per page: max_frames shrinks for many relays (frame data <= ~4 MB)
TARGET_FIELDS = ("target_x", "target_y")  # optional trace columns: the planner's chosen cell
MOVES = ("north", "east", "south", "west")
STEPS = "abcdefghi"  # a path step (dx, dy) in {-1, 0, 1}^2 as one letter (encode_path)
ACTIONS = ("start", "north", "east", "south", "west", "hover", "recharge", "end")


class ReplayError(ValueError):
    """The run folder cannot be replayed (a file missing or not matching); the message says why."""


class ReplayWarning(UserWarning):
    """The page was written, but a rebuilt total differs from metrics.json (shown on the page too)."""


def max_frames_for(relays: int) -> int:
    """Frames allowed for ``relays`` relays: each frame carries about ``relays + 8`` numbers."""
    return max(500, min(MAX_FRAMES, VALUE_BUDGET // (relays + 8)))


def read_trace(path: Path) -> dict[str, list]:
    """trace.csv as columns (typed); the target columns only when the file has them."""
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            if header is None or tuple(header[: len(TRACE_FIELDS)]) != TRACE_FIELDS:
                raise ReplayError(f"{path}: not a trace (its header must start with {','.join(TRACE_FIELDS)})")
            extra = {name: header.index(name) for name in TARGET_FIELDS if name in header}
            cols: dict[str, list] = {k: [] for k in ("time_s", "x", "y", "action", "refused", "energy_j", "bits", "relay")}
            targets: list[tuple[int, int]] = []
            for n, row in enumerate(reader, start=2):
                try:
                    cols["time_s"].append(float(row[0]))
                    cols["x"].append(int(row[1]))
                    cols["y"].append(int(row[2]))
                    if row[3] not in ACTIONS[1:-1]:
                        raise ValueError(f"unknown action {row[3]!r}")
                    cols["action"].append(row[3])
                    cols["refused"].append(row[4] == "1")
                    cols["energy_j"].append(float(row[5]))
                    cols["bits"].append(int(row[6]))
                    cols["relay"].append(int(row[7]))
                    if len(extra) == 2:
                        tx, ty = row[extra["target_x"]], row[extra["target_y"]]
                        targets.append((int(tx), int(ty)) if tx not in ("", "-1") and ty not in ("", "-1") else (-1, -1))
                except (IndexError, ValueError) as e:
                    raise ReplayError(f"{path}, line {n}: {e}") from None
    except OSError as e:
        raise ReplayError(f"{path}: cannot read the trace: {e.strerror or e}") from None
    except (csv.Error, UnicodeDecodeError) as e:  # e.g. a field over csv's size limit, bytes not UTF-8
        raise ReplayError(f"{path}: not a readable trace: {e}") from None
    if len(extra) == 2:
        cols["target"] = targets
    return cols


def read_metrics(path: Path) -> dict:
    try:
        metrics = json.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise ReplayError(f"{path}: cannot read the metrics: {e.strerror or e}") from None
    except ValueError as e:
        raise ReplayError(f"{path}: not JSON: {e}") from None
    need = ("seed", "end_time_s", "data_collected_bits", "data_dropped_bits", "data_buffered_bits", "relays")
    missing = [k for k in need if not isinstance(metrics, dict) or k not in metrics]
    if missing:
        raise ReplayError(f"{path}: not an episode's metrics (missing {', '.join(missing)})")
    return metrics


def _same_drawing(scenario: Scenario, recorded: Path) -> None:
    """A scenario given for a run folder that has its own scenario.json must draw the same world:
    the relays' cells and traffic are checked against metrics.json, but not the grid, the safe
    spots or the start."""
    try:
        run = json.loads(recorded.read_text(encoding="utf-8"))
        theirs = (run["grid"]["size"], float(run["grid"]["cell_m"]), run["safe_spots"], run["mobile"]["start"])
    except (OSError, ValueError, TypeError, KeyError):
        return  # a damaged scenario.json: the scenario given replaces it
    ours = (scenario.grid.size, float(scenario.grid.cell_m), [list(c) for c in scenario.safe_spots], list(scenario.mobile.start))
    for field, a, b in zip(("grid.size", "grid.cell_m", "safe_spots", "mobile.start"), ours, theirs):
        if a != b:
            raise ReplayError(f"--scenario: {field} is {a}, the run's scenario.json says {b}: not the run's scenario")


def run_scenario(run_dir: Path, metrics: dict, scenario: Scenario | None = None,
                 limits: Limits = DEFAULT_LIMITS) -> Scenario:
    """The run's scenario: ``scenario`` if given, else ``run_dir/scenario.json`` within the work
    budget ``limits`` (the folder may not be the one a run wrote); with the run's seed."""
    path = run_dir / "scenario.json"
    if scenario is not None and path.is_file():
        _same_drawing(scenario, path)
    if scenario is None:
        if not path.is_file():
            raise ReplayError(f"{run_dir}: no scenario.json in the run folder; give the scenario file (--scenario FILE)")
        try:
            scenario = parse_scenario(json.loads(path.read_text(encoding="utf-8")), str(path), limits=limits)
        except (OSError, ValueError, RecursionError) as e:  # ScenarioError is a ValueError
            raise ReplayError(str(e) if isinstance(e, ScenarioError) else f"{path}: {e}") from None
    if scenario.seed != metrics["seed"]:  # the run may have overridden the file's seed (--seed)
        try:
            scenario = scenario.with_seed(metrics["seed"])
        except ScenarioError as e:
            raise ReplayError(f"{run_dir / 'metrics.json'}: {e}") from None
    if "scenario" in metrics and metrics["scenario"] != scenario.name:
        raise ReplayError(f"{run_dir}: the run is of scenario {metrics['scenario']!r}, not {scenario.name!r}")
    return scenario


def rebuild(plan: TrafficPlan, trace: dict[str, list], end_time_s: float, tolerance_s: float = 0.0) -> dict[str, np.ndarray]:
    """Per row (and the end): each relay's buffered bits and the cumulative drops, by relay.

    ``tolerance_s``: how far the trace's times may be from the model's (trace.csv rounds them to
    the millisecond). A row takes in the arrivals up to its time, and those up to ``t + tolerance_s``
    when its collection needs them (the model had them buffered).
    """
    bank = RelayBank(plan)
    k, n = bank.count, len(trace["time_s"])
    buffered = np.zeros((n + 1, k), dtype=np.int64)
    dropped = np.zeros((n + 1, k), dtype=np.int64)
    times, bits, relay = trace["time_s"], trace["bits"], trace["relay"]
    top = plan.horizon_s
    for i in range(n):
        t = min(times[i], top)
        bank.sync(max(bank.now, t))
        if bits[i] > 0:
            if not 0 <= relay[i] < k:
                raise ReplayError(f"trace.csv, row {i + 1}: collected from relay {relay[i]}, the scenario has {k}")
            if tolerance_s and bank.buffered[relay[i]] < bits[i]:
                bank.sync(min(top, t + tolerance_s))
            got = bank.collect(relay[i], bits[i], t)
            if got != bits[i]:
                raise ReplayError(f"trace.csv, row {i + 1}: {bits[i]} bits collected from relay {relay[i]}, "
                                  f"which buffers only {got} in this scenario: the trace is of another world")
        buffered[i] = bank.buffered
        dropped[i] = bank.dropped_bits
    bank.sync(min(max(end_time_s, bank.now), top))
    buffered[n] = bank.buffered
    dropped[n] = bank.dropped_bits
    return {"buffered": buffered, "dropped": dropped, "generated": bank.generated_bits()}


def check_against_metrics(rebuilt: dict[str, np.ndarray], trace: dict[str, list], metrics: dict, plan: TrafficPlan) -> list[str]:
    """Problems that rule the replay out raise; returned: the totals that differ from metrics.json."""
    cells = [list(map(int, r.cell)) for r in plan.relays]
    if [r.get("cell") for r in metrics["relays"]] != cells:
        raise ReplayError("metrics.json: the relays are not where this scenario puts them (another scenario or seed?)")
    got = {
        "data_collected_bits": int(sum(trace["bits"])),
        "data_dropped_bits": int(rebuilt["dropped"][-1].sum()),
        "data_buffered_bits": int(rebuilt["buffered"][-1].sum()),
    }
    if got["data_collected_bits"] != metrics["data_collected_bits"]:
        raise ReplayError(f"trace.csv: {got['data_collected_bits']} bits collected in all, metrics.json says "
                          f"{metrics['data_collected_bits']}: not the same run")
    return [f"{k} {v} (metrics.json: {metrics[k]})" for k, v in got.items() if v != metrics[k]]


def select_rows(actions: list[str], limit: int) -> tuple[list[int], int]:
    """Trace rows kept as frames, and the stride (1: every row)."""
    n = len(actions)
    if n <= limit:
        return list(range(n)), 1
    stride = math.ceil(n / limit)
    while True:
        keep = set(range(0, n, stride))
        keep.add(n - 1)
        for i, a in enumerate(actions):
            if a == "recharge":
                keep.update((i - 1, i) if i else (i,))
        if len(keep) <= limit or stride >= n:
            return sorted(keep), stride
        stride += 1


def recharge_sessions(actions: list[str], refused: list[bool]) -> list[int]:
    """Cumulative charging sessions per row, counted as the model does (docs/model.md)."""
    count, charging, out = 0, False, []
    for a, r in zip(actions, refused):
        if a in MOVES and not r:
            charging = False
        elif a == "recharge" and not charging:
            count, charging = count + 1, True
        out.append(count)
    return out


def replay_data(title: str, scenario: Scenario, trace: dict[str, list], metrics: dict,
                plan: TrafficPlan | None = None, max_frames: int | None = None, end_time_s: float | None = None) -> dict:
    """Everything the page shows, as plain JSON-able columns.

    ``end_time_s`` is the model's exact end (with a trace of exact times); without it the times
    are trace.csv's (rounded to the millisecond) and a total that comes out different from
    metrics.json (an arrival within a millisecond of a collection, docs/replay.md) is reported
    in the page's ``warnings`` rather than refused.
    """
    plan = plan or build_traffic(scenario)
    exact = end_time_s is not None
    end_t = float(end_time_s if exact else metrics["end_time_s"])
    rebuilt = rebuild(plan, trace, end_t, 0.0 if exact else CSV_TIME_TOLERANCE_S)
    differ = check_against_metrics(rebuilt, trace, metrics, plan)
    if differ and exact:
        raise ReplayError("the rebuilt episode does not match metrics.json: " + "; ".join(differ))
    k, n = len(plan.relays), len(trace["time_s"])
    rows, stride = select_rows(trace["action"], max_frames or max_frames_for(k))
    sessions = recharge_sessions(trace["action"], trace["refused"])
    cum_bits = np.cumsum(np.asarray(trace["bits"], dtype=np.int64)) if n else np.zeros(0, dtype=np.int64)
    start = tuple(scenario.mobile.start)
    battery = float(scenario.mobile.battery_j)
    last = rows[-1] if rows else None
    idx = [*rows, n]  # the rebuilt arrays' rows of each frame after the start; n = the end
    t = [0.0, *(trace["time_s"][i] for i in rows), end_t]
    e = [battery, *(trace["energy_j"][i] for i in rows), float(metrics.get("final_energy_j", trace["energy_j"][last] if n else battery))]
    a = [0, *(ACTIONS.index(trace["action"][i]) for i in rows), ACTIONS.index("end")]
    collected = [0, *(int(cum_bits[i]) for i in rows), int(cum_bits[-1]) if n else 0]
    buffered = np.vstack([np.zeros((1, k), dtype=np.int64), rebuilt["buffered"][idx]])
    dropped = np.vstack([np.zeros((1, k), dtype=np.int64), rebuilt["dropped"][idx]])
    cap = np.array([r.buffer_bits for r in plan.relays], dtype=np.float64)
    fill = np.rint(1000 * buffered / cap).astype(np.int64)  # per mille of capacity, for drawing
    drops = np.diff(dropped, axis=0, prepend=dropped[:1])  # bits dropped since the previous frame
    overflow = [[int(f), int(r)] for f, r in zip(*np.nonzero(drops))]
    frames = len(t)
    data = {
        "version": 1,
        "title": title,
        "scenario": scenario.name,
        "seed": scenario.seed,
        "grid": scenario.grid.size,
        "cell_m": float(scenario.grid.cell_m),
        "slot_s": float(scenario.slot_s),
        "horizon_s": float(scenario.horizon_s),
        "battery_j": battery,
        "start": list(start),
        "safe": [list(c) for c in scenario.safe_spots],
        "relays": [{"id": i, "x": int(r.cell[0]), "y": int(r.cell[1]), "capacity_bits": int(r.buffer_bits),
                    "active_from_s": float(r.active_from_s)} for i, r in enumerate(plan.relays)],
        "actions": list(ACTIONS),
        "decimation": {"rows": n, "frames": frames, "stride": stride, "max_frames": max_frames or max_frames_for(k)},
        "metrics": {key: metrics[key] for key in ("data_collected_bits", "data_dropped_bits", "data_buffered_bits",
                                                   "data_generated_bits", "recharges", "depleted", "end_time_s")
                    if key in metrics},
        "t": [round(v, 3) for v in t],
        "path": encode_path(start, trace, float(scenario.slot_s)),
        "e": [round(v) for v in e],
        "a": a,
        "refused": [f + 1 for f, i in enumerate(rows) if trace["refused"][i]],
        "served": [[f + 1, trace["relay"][i]] for f, i in enumerate(rows) if trace["bits"][i] > 0],
        "collected": _deltas(collected),
        "dropped": _deltas(dropped.sum(axis=1).tolist()),
        "buffered": buffered.sum(axis=1).tolist(),
        "recharges": _deltas([0, *(sessions[i] for i in rows), sessions[-1] if n else 0]),
        "fill": fill.T.tolist(),  # relay-major: fill[k][frame]
        "overflow": overflow,  # [frame, relay]: the relay dropped data since the previous frame
        "warnings": ["rebuilt from trace.csv: " + w for w in differ],
    }
    if "target" in trace:
        pairs = [(-1, -1), *(trace["target"][i] for i in rows), (-1, -1)]
        data["target"] = [[f, tx, ty] for f, (tx, ty) in enumerate(pairs) if tx >= 0]
    return data


def encode_path(start: tuple[int, int], trace: dict[str, list], slot_s: float) -> dict:
    """Every row's cell, undecimated, one letter per row: ``STEPS[(dx + 1) * 3 + (dy + 1)]``
    from the previous cell; each row is ``slot_s`` after the previous one unless listed in
    ``times`` (recharges): [row, time_s]. Rows are numbered from 1 (0 is the start)."""
    steps, times = [], []
    px, py, pt = start[0], start[1], 0.0
    for i, (x, y, t) in enumerate(zip(trace["x"], trace["y"], trace["time_s"]), start=1):
        dx, dy = x - px, y - py
        if abs(dx) > 1 or abs(dy) > 1:
            raise ReplayError(f"trace.csv, row {i}: the node jumps from {[px, py]} to {[x, y]} in one slot")
        steps.append(STEPS[(dx + 1) * 3 + (dy + 1)])
        if abs(t - (pt + slot_s)) > 1e-3:
            times.append([i, round(t, 3)])
        px, py, pt = x, y, t
    return {"steps": "".join(steps), "times": times}


def _deltas(values: list[int]) -> list[int]:
    """Per-frame increments of a cumulative counter (mostly zeros: short in JSON)."""
    return [int(b - a) for a, b in zip([0, *values[:-1]], values)]


def render_page(data: dict) -> str:
    from simulator.replay_page import PAGE
    from simulator.replay_script import SCRIPT

    payload = json.dumps(data, separators=(",", ":"), allow_nan=False)
    payload = payload.replace("<", "\\u003c")  # no "</script>" inside the data block
    title = data["title"].replace("&", "&amp;").replace("<", "&lt;")
    parts = {"TITLE": title, "DATA": payload, "SCRIPT": SCRIPT}
    return re.sub(r"\{\{(TITLE|DATA|SCRIPT)\}\}", lambda m: parts[m.group(1)], PAGE)  # one pass: no re-expansion


def trace_columns(trace: Trace) -> dict[str, list]:
    """An in-memory trace (``sim.trace``) as read_trace's columns, with the model's exact times."""
    cols = {name: getattr(trace, name) for name in ("time_s", "x", "y", "action", "refused", "energy_j", "bits", "relay")}
    cols["refused"] = [bool(r) for r in cols["refused"]]
    cols["target"] = list(zip(trace.target_x, trace.target_y))
    return cols


def exact_data(sim: Simulation, scenario: Scenario, metrics: dict, title: str, max_frames: int | None = None) -> dict:
    """replay_data of an episode just run: its own traffic and the model's exact times."""
    end = sim.end_time_s if sim.end_time_s is not None else sim.env.now
    return replay_data(title, scenario, trace_columns(sim.trace), metrics, sim.plan, max_frames, float(end))


def episode_page(sim: Simulation, metrics: dict, title: str, max_frames: int | None = None) -> str:
    """The replay page of an episode just run, from memory (compare's showcase episodes)."""
    return render_page(exact_data(sim, sim.scenario, metrics, title, max_frames))


def write_replay(run_dir: str | Path, scenario: Scenario | None = None, *, sim: Simulation | None = None,
                 out: str | Path | None = None, max_frames: int | None = None,
                 limits: Limits = DEFAULT_LIMITS) -> Path:
    """Write ``run_dir/replay.html`` (or ``out``) from the run's trace.csv and metrics.json.

    ``scenario`` defaults to ``run_dir/scenario.json``. ``sim``, the episode just run, gives its
    traffic plan and exact times instead (no millisecond rounding; the plan streams its packets
    again, block by block, the same draws). Raises ReplayError naming the file and the problem.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ReplayError(f"{run_dir}: not a run folder")
    metrics = read_metrics(run_dir / "metrics.json")
    if sim is not None:
        scenario = scenario or sim.scenario
    scenario = run_scenario(run_dir, metrics, scenario, limits)
    title = run_dir.resolve().name
    if sim is not None:
        data = exact_data(sim, scenario, metrics, title, max_frames)
    else:
        data = replay_data(title, scenario, read_trace(run_dir / "trace.csv"), metrics, None, max_frames)
    for w in data["warnings"]:
        warnings.warn(w, ReplayWarning, stacklevel=2)
    page = render_page(data)
    target = Path(out) if out is not None else run_dir / "replay.html"
    atomic.write_text(target, page)
    return target
