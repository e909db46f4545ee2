"""The columnar trace: rows kept exactly across stage flushes, the buffered matrix bounded by its
sampling stride, and trace.csv written from the columns."""

from __future__ import annotations

import csv
import io
import tracemalloc

import numpy as np
import pytest

import simulator.trace as trace_module
from planners import make_planner
from simulator.episode import run_episode
from simulator.outputs import trace_csv
from simulator.trace import ACTIONS, TRACE_FIELDS, Trace


def make_rows(n: int, relays: int, seed: int = 0) -> tuple[list[tuple], list[list[int]]]:
    rng = np.random.default_rng(seed)
    rows, buffered = [], []
    for i in range(n):
        action = ACTIONS[int(rng.integers(len(ACTIONS)))]
        rows.append((10.0 * i + float(rng.random()), int(rng.integers(20)), int(rng.integers(20)), action,
                     bool(rng.random() < 0.1), float(rng.random() * 3.6e5), int(rng.integers(0, 2**40)),
                     int(rng.integers(-1, relays)), float(rng.normal()), int(rng.integers(-1, 20)), int(rng.integers(-1, 20))))
        buffered.append([int(v) for v in rng.integers(0, 2_000_000, size=relays)])
    return rows, buffered


@pytest.mark.parametrize("relays", [0, 3, 40])
def test_rows_read_back_exactly_across_stage_flushes(relays):
    t = Trace(relays, capacity_bits=2_000_000)
    n = 3 * t.stage_rows + 7  # three full stages and a partial one
    rows, buffered = make_rows(n, relays)
    for row, held in zip(rows, buffered):
        t.append(row, list(held))
    assert len(t) == n
    for i, name in enumerate(TRACE_FIELDS):
        values = getattr(t, name)
        assert values == [row[i] for row in rows], name
        assert all(type(v) is type(row[i]) for v, row in zip(values, rows)), name  # Python values, as before
    assert t.buffered.shape == (n, relays)
    assert t.buffered.tolist() == buffered
    assert t.buffered_stride == 1


def test_reading_between_appends_keeps_every_row():
    t = Trace(2)
    rows, buffered = make_rows(10, 2)
    for i, (row, held) in enumerate(zip(rows, buffered)):
        t.append(row, held)
        assert t.x[-1] == row[1] and len(t) == i + 1  # a read mid-episode sees the rows so far
    assert t.time_s == [r[0] for r in rows]


def test_columns_are_arrays_and_read_only():
    t = Trace(2)
    rows, buffered = make_rows(5, 2)
    for row, held in zip(rows, buffered):
        t.append(row, held)
    x = t.column("x")
    assert isinstance(x, np.ndarray) and x.tolist() == [r[1] for r in rows]
    with pytest.raises(ValueError):
        x[0] = 99
    with pytest.raises(KeyError, match="not one of"):
        t.column("speed")
    with pytest.raises(AttributeError):
        t.speed


def test_buffered_matrix_is_bounded_by_a_doubling_stride(monkeypatch):
    monkeypatch.setattr(trace_module, "BUFFERED_CELLS", 5 * 100)  # 100 vectors of 5 relays at most
    t = Trace(5)
    n = 1000
    rows, buffered = make_rows(n, 5)
    for row, held in zip(rows, buffered):
        t.append(row, held)
    assert t.buffered_stride == 16  # 1000 rows in 100 samples: 1, 2, 4, 8 are too fine
    samples = t.buffered_samples
    assert len(samples) <= 100 and samples.size <= trace_module.BUFFERED_CELLS
    assert t.buffered_sample_rows.tolist() == list(range(0, n, 16))
    assert samples.tolist() == [buffered[r] for r in range(0, n, 16)]
    per_row = t.buffered  # one vector per row: the latest sample at or before it
    assert per_row.shape == (n, 5)
    assert per_row.tolist() == [buffered[r - r % 16] for r in range(n)]
    assert len(t.x) == n  # the other columns keep every row


def test_stride_sampling_is_exact_across_unaligned_flushes(monkeypatch):
    """Reads mid-episode flush the stage at rows that are not multiples of the stride: the samples
    kept are still exactly rows 0, s, 2s, ..."""
    monkeypatch.setattr(trace_module, "BUFFERED_CELLS", 3 * 50)  # 50 vectors of 3 relays at most
    t = Trace(3)
    n = 1000
    rows, buffered = make_rows(n, 3, seed=5)
    for i, (row, held) in enumerate(zip(rows, buffered)):
        t.append(row, held)
        if i % 37 == 0:
            t.column("x")  # a flush of the rows so far
    stride = t.buffered_stride
    assert stride == 32  # 1000 rows in 50 samples
    assert t.buffered_sample_rows.tolist() == list(range(0, n, stride))
    assert t.buffered_samples.tolist() == [buffered[r] for r in range(0, n, stride)]


def test_buffered_dtype_follows_the_largest_capacity():
    small, large = Trace(2, capacity_bits=2**31 - 1), Trace(2, capacity_bits=10**12)
    for t, held in ((small, [2**31 - 1, 0]), (large, [10**12, 2**40])):
        t.append(make_rows(1, 2)[0][0], held)
        assert t.buffered.tolist() == [held]
    assert small.buffered.dtype == np.int32 and large.buffered.dtype == np.int64


def test_trace_memory_is_columnar():
    """100,000 rows of 6 relays in arrays: ~80 bytes a row, where a tuple and a list per row
    took ~400."""
    rows, buffered = make_rows(2000, 6)
    tracemalloc.start()
    t = Trace(6)
    for i in range(100_000):
        t.append(rows[i % 2000], buffered[i % 2000][:])
    t.column("x")  # everything moved into the columns
    size, _ = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert len(t) == 100_000
    assert size < 100_000 * 160  # columns grown by doubling: at most twice ~80 bytes a row


def test_trace_csv_is_written_from_the_columns(tiny):
    sim, _ = run_episode(tiny(), make_planner("greedy"))
    text = trace_csv(sim)
    lines = list(csv.reader(io.StringIO(text)))
    assert tuple(lines[0]) == TRACE_FIELDS and len(lines) == len(sim.trace) + 1
    t = sim.trace
    for i, line in enumerate(lines[1:]):
        assert line[0] == f"{t.time_s[i]:.3f}" and line[5] == f"{t.energy_j[i]:.3f}" and line[8] == f"{t.reward[i]:.4f}"
        assert line[3] == t.action[i] and line[4] == str(int(t.refused[i]))
        assert [int(line[j]) for j in (1, 2, 6, 7, 9, 10)] == [t.x[i], t.y[i], t.bits[i], t.relay[i], t.target_x[i], t.target_y[i]]
    assert text.endswith("\n") and "\r" not in text
