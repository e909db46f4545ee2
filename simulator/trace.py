"""The episode trace: one row per slot (and per recharge), stored column by column.

Memory is O(rows), in NumPy columns (about 50 bytes a row), not a Python tuple per row: the model
appends a row as one tuple to a small staging list and its relays' buffered bits to one flat
staging list, and a full stage (``stage_rows``: 256 rows; with more than 64 relays fewer, about
16k relay values, but never fewer than 32 rows) is moved into the columns in one go; the columns grow
by doubling. No list per row and a small stage keep the cyclic garbage collector out of an
episode (a staged list stays tracked until its flush; 4,096 of them made the young generation's
survivors promote until a full collection of the heap ran, about one episode in three) and the
stage in the processor's cache (~115 kB of Python objects, where it was ~1.6 MB).

Each row's per-relay buffered bits go to a (samples x K) integer matrix (int32 when every relay's
capacity fits in it, else int64). It keeps every row while it holds at most ``BUFFERED_CELLS``
(10 million) values, which is every scenario within the default work budget (``trace`` cells,
simulator/budget.py). Past that (a raised budget: many relays over a long horizon) it keeps every
``buffered_stride``-th row, the stride doubling (every other sample dropped) each time the matrix
would outgrow the bound: memory stays at most ``BUFFERED_CELLS`` values (40 MB as int32) for any
horizon. ``buffered`` reads one vector per row (a row between samples carries the latest sample at
or before it); ``buffered_samples`` and ``buffered_sample_rows`` give the kept samples themselves.
"""

from __future__ import annotations

import numpy as np

# target_x, target_y: the cell the planner said it heads for (its Decision's target), -1 when none
TRACE_FIELDS = ("time_s", "x", "y", "action", "refused", "energy_j", "bits", "relay", "reward", "target_x", "target_y")
ACTIONS = ("north", "east", "south", "west", "hover", "recharge")  # the action column's codes
_DTYPES = (np.float64, np.int32, np.int32, np.uint8, np.bool_, np.float64, np.int64, np.int32, np.float64, np.int32, np.int32)
_ACTION_CODE = {name: code for code, name in enumerate(ACTIONS)}

BUFFERED_CELLS = 10_000_000  # relay values the buffered matrix holds at most
STAGE_ROWS = 256
STAGE_MIN_ROWS = 32
STAGE_CELLS = 16_384  # relay values a stage holds with many relays (more above 512 relays: 32 rows)
_INT32_MAX = np.iinfo(np.int32).max


class Trace:
    """One row per slot (and per recharge); columns are read as attributes (``trace.x`` is a
    list), or as arrays by ``column(name)``; ``buffered`` holds each row's per-relay buffered bits."""

    def __init__(self, relays: int = 0, capacity_bits: int = _INT32_MAX) -> None:
        if relays < 0:
            raise ValueError(f"relays: {relays} is negative")
        self.relays = relays
        self.stage_rows = max(STAGE_MIN_ROWS, min(STAGE_ROWS, STAGE_CELLS // max(relays, 1)))
        self._buffered_dtype = np.int32 if capacity_bits <= _INT32_MAX else np.int64
        self._max_samples = max(1, BUFFERED_CELLS // max(relays, 1))
        self._staged: list[tuple] = []
        self._staged_buffered: list[int] = []  # the staged rows' buffered bits, row after row
        self._n = 0  # rows moved into the columns
        self._columns = [np.empty(0, dtype=d) for d in _DTYPES]
        self._samples = np.empty((0, relays), dtype=self._buffered_dtype)
        self._n_samples = 0
        self._stride = 1  # rows per kept buffered vector

    def append(self, row: tuple, buffered: list[int]) -> None:
        """Add a row (the values of TRACE_FIELDS, in order) and its relays' buffered bits (copied:
        one flat list for the whole stage, no list per row)."""
        staged = self._staged
        staged.append(row)
        self._staged_buffered.extend(buffered)
        if len(staged) >= self.stage_rows:
            self._flush()

    def __len__(self) -> int:
        return self._n + len(self._staged)

    def __getattr__(self, name: str) -> list:
        if name in TRACE_FIELDS:
            return self.column(name).tolist() if name != "action" else [ACTIONS[c] for c in self.column(name).tolist()]
        raise AttributeError(name)

    def column(self, name: str) -> np.ndarray:
        """A column as an array (read-only view); ``action`` as its codes into ACTIONS."""
        if name not in TRACE_FIELDS:
            raise KeyError(f"trace column {name!r}: not one of {TRACE_FIELDS}")
        self._flush()
        view = self._columns[TRACE_FIELDS.index(name)][: self._n]
        view.flags.writeable = False
        return view

    @property
    def buffered_stride(self) -> int:
        """Rows per kept buffered vector: 1 (every row) until the matrix reaches its bound."""
        self._flush()
        return self._stride

    @property
    def buffered(self) -> np.ndarray:
        """Per row, each relay's buffered bits: a (rows x relays) array (read-only)."""
        self._flush()
        samples = self._samples[: self._n_samples]
        out = samples if self._stride == 1 else samples[np.arange(self._n) // self._stride]
        out.flags.writeable = False
        return out

    @property
    def buffered_samples(self) -> np.ndarray:
        """The buffered vectors kept (a row every ``buffered_stride`` rows), read-only."""
        self._flush()
        view = self._samples[: self._n_samples]
        view.flags.writeable = False
        return view

    @property
    def buffered_sample_rows(self) -> np.ndarray:
        """The row of each kept buffered vector."""
        self._flush()
        return np.arange(self._n_samples, dtype=np.int64) * self._stride

    # --- staging into the columns ---------------------------------------------------------

    def _flush(self) -> None:
        staged = self._staged
        if not staged:
            return
        m, start = len(staged), self._n
        columns = list(zip(*staged))
        columns[3] = [_ACTION_CODE[a] for a in columns[3]]
        for i, values in enumerate(columns):
            col = self._columns[i] = _room(self._columns[i], start + m)
            col[start : start + m] = np.fromiter(values, col.dtype, m)  # (a fifth less than from the tuple)
        self._n = start + m
        self._keep_samples(start, m, self._staged_buffered)
        staged.clear()
        self._staged_buffered.clear()

    def _keep_samples(self, first_row: int, rows: int, values: list[int]) -> None:
        """Keep the buffered vectors of rows ``first_row`` .. ``first_row + rows - 1`` (``values``:
        theirs, row after row) that fall on the stride."""
        while True:
            stride = self._stride
            first = -first_row % stride  # the first of these rows on the stride
            n = len(range(first, rows, stride))
            if self._n_samples + n <= self._max_samples:
                break
            kept = self._samples[: self._n_samples : 2].copy()  # rows 0, 2s, 4s, ...: a stride of 2s
            self._samples[: len(kept)] = kept
            self._n_samples = len(kept)
            self._stride = 2 * stride
        if not n:
            return
        k = self.relays
        self._samples = _room(self._samples, self._n_samples + n, self._max_samples)
        block = np.fromiter(values, dtype=self._buffered_dtype, count=rows * k).reshape(rows, k)
        self._samples[self._n_samples : self._n_samples + n] = block[first::stride]
        self._n_samples += n


def _room(a: np.ndarray, rows: int, most: int | None = None) -> np.ndarray:
    """``a`` with room for ``rows`` rows: the same array, or a copy grown by doubling (at most
    ``most`` rows)."""
    if rows <= len(a):
        return a
    size = max(rows, 2 * len(a), 256)
    if most is not None:
        size = max(rows, min(size, most))
    grown = np.empty((size, *a.shape[1:]), dtype=a.dtype)
    grown[: len(a)] = a
    return grown
