"""The DQN encoders reproduce the golden features bit for bit, one observation at a time and in batches.

The shipped models were trained on these features and simulation traces depend on them, so
``tests/data/encoding_golden.npz`` freezes them: observations recorded from every shipped scenario
(several seeds) and from random training worlds, plus hand-made edge cases, with their features,
masks and candidates as the encoder computed them when the file was made
(``tests/data/make_encoding_golden.py``; this test only reads it). Any change to a feature must
come with a new encoding version and a regenerated file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planners.dqn import encoding, encoding_geometry
from planners.layout_cache import LayoutCache
from simulator.moves import Move
from simulator.observation import Observation

GOLDEN = Path(__file__).parent / "data" / "encoding_golden.npz"


class Golden:
    def __init__(self, path: Path):
        with np.load(path) as data:
            self.arrays = {name: data[name] for name in data.files}
        self.observations = [Observation.model_validate_json(str(t)) for t in self.arrays["observations"]]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.arrays[name]

    def candidates(self, i: int) -> np.ndarray:
        return self["candidates"][i, : self["n_candidates"][i]]


@pytest.fixture(scope="module")
def golden() -> Golden:
    return Golden(GOLDEN)


def _exactly(got: np.ndarray, want: np.ndarray) -> None:
    assert got.dtype == want.dtype and got.shape == want.shape
    assert np.array_equal(got, want), f"differs at {np.flatnonzero(got.ravel() != want.ravel())[:10]}"


def test_golden_covers_the_branches(golden):
    """The stored sample reaches what the comparison must cover (else the test proves little)."""
    obs = golden.observations
    moves_mask, targets_mask = golden["moves_mask"], golden["targets_mask"]
    assert GOLDEN.stat().st_size < 1_000_000 and len(obs) > 500
    assert golden["moves_features"].shape == (len(obs), encoding.MOVES_DIM)
    assert golden["targets_features"].shape == (len(obs), encoding.TARGETS_DIM)
    assert (~moves_mask).any() and moves_mask.all(axis=1).any() and (moves_mask.sum(axis=1) == 1).any()
    assert any(not m[1:].any() for m in targets_mask) and any(m[1:].all() for m in targets_mask)
    sizes = {len(o.relays) for o in obs}
    assert {0, 1} <= sizes and max(sizes) > encoding.RELAY_SLOTS and len(sizes) > 5
    assert {0.0, 1.0, 1.5} <= {o.range_cells for o in obs}
    assert any(None in o.relays.last_collected_s for o in obs)
    assert any(Move.hover not in o.allowed_moves for o in obs)
    assert any(o.position in o.safe_spots for o in obs) and any(o.energy_j == 0 for o in obs)
    assert any(o.grid_size ** 2 * (len(o.relays) + 1) > encoding_geometry.TABLE_LIMIT for o in obs)
    assert golden["edge_case"].any() and not golden["edge_case"].all()


def test_single_observations_are_golden(golden):
    for i, o in enumerate(golden.observations):
        features, mask = encoding.encode_moves(o)
        _exactly(features, golden["moves_features"][i])
        _exactly(mask, golden["moves_mask"][i])
        _exactly(encoding.move_mask(o), golden["move_mask"][i])
        features, mask, cand = encoding.encode_targets(o)
        _exactly(features, golden["targets_features"][i])
        _exactly(mask, golden["targets_mask"][i])
        _exactly(cand, golden.candidates(i))
        _exactly(encoding.candidates(o), golden.candidates(i))


@pytest.mark.parametrize("chunk, shuffle", [(None, False), (97, False), (53, True)])
def test_batches_are_golden(golden, chunk, shuffle):
    """Whole, in chunks of one layout at a time, and shuffled (mixed layouts), row for row."""
    order = np.arange(len(golden.observations))
    if shuffle:
        np.random.default_rng(1).shuffle(order)
    chunk = chunk or len(order)
    for start in range(0, len(order), chunk):
        rows = order[start : start + chunk]
        batch = [golden.observations[i] for i in rows]
        features, mask = encoding.encode_moves_batch(batch)
        _exactly(features, golden["moves_features"][rows])
        _exactly(mask, golden["moves_mask"][rows])
        features, mask, cands = encoding.encode_targets_batch(batch)
        _exactly(features, golden["targets_features"][rows])
        _exactly(mask, golden["targets_mask"][rows])
        assert len(cands) == len(rows)
        for i, cand in zip(rows, cands):
            _exactly(cand, golden.candidates(i))


def test_layouts_too_big_to_tabulate_are_golden(golden, monkeypatch):
    """A layout over TABLE_LIMIT is tabulated for the observed cells only: the same numbers, alone or
    mixed into a batch with fully tabulated ones."""
    obs = golden.observations[::4]
    sizes = [o.grid_size ** 2 * (len(o.relays) + 1) for o in obs]
    limit = int(np.median(sizes))
    assert any(s > limit for s in sizes) and any(s <= limit for s in sizes)
    monkeypatch.setattr(encoding_geometry, "TABLE_LIMIT", limit)
    _fresh_cache(monkeypatch)
    rows = np.arange(len(golden.observations))[::4]
    features, mask = encoding.encode_moves_batch(obs)
    _exactly(features, golden["moves_features"][rows])
    _exactly(mask, golden["moves_mask"][rows])
    features, mask, cands = encoding.encode_targets_batch(obs)
    _exactly(features, golden["targets_features"][rows])
    _exactly(mask, golden["targets_mask"][rows])
    for j, (i, o) in enumerate(zip(rows, obs)):
        _exactly(cands[j], golden.candidates(i))
        _exactly(encoding.encode_moves(o)[0], golden["moves_features"][i])
        _exactly(encoding.encode_targets(o)[0], golden["targets_features"][i])
        _exactly(encoding.move_mask(o), golden["move_mask"][i])
    big = [lay for lay in _cached_layouts() if lay.tables is None]
    assert big and all(lay._cell_lists for lay in big)  # visited cells' rows are kept (rebuilt every call before)
    for i, o in zip(rows, obs):  # and read back from there, the same numbers
        _exactly(encoding.encode_targets(o)[0], golden["targets_features"][i])
        _exactly(encoding.move_mask(o), golden["move_mask"][i])


def _fresh_cache(monkeypatch, budget: int = encoding_geometry.CACHE_BUDGET_BYTES) -> None:
    monkeypatch.setattr(encoding_geometry, "_cache", LayoutCache(budget, encoding_geometry._dropped))
    monkeypatch.setattr(encoding_geometry, "_last", [(None,) * 6])


def _cached_layouts() -> list:
    return list(encoding_geometry._cache.items.values())


def test_the_layout_cache_stays_within_its_budget_and_changes_no_number(golden, monkeypatch):
    """The encoder's per-layout tables are an LRU bounded in bytes: with a budget of about two
    layouts, encoding every golden observation (one at a time and as batches, twice over) keeps the
    counted bytes under it, evicts, and gives the golden numbers; the layout in use stays."""
    obs = golden.observations
    _fresh_cache(monkeypatch)
    for o in obs:
        encoding.encode_moves(o)
    sizes = sorted(lay.nbytes for lay in _cached_layouts())
    budget = sizes[-1] + sizes[-2]
    _fresh_cache(monkeypatch, budget)
    for _ in range(2):
        for i, o in enumerate(obs):
            _exactly(encoding.encode_moves(o)[0], golden["moves_features"][i])
            _exactly(encoding.encode_targets(o)[0], golden["targets_features"][i])
            assert encoding_geometry.cache_bytes() <= budget
            assert encoding_geometry.layout_of(o).cached
        _exactly(encoding.encode_moves_batch(obs)[0], golden["moves_features"])
    cached = _cached_layouts()
    assert len(cached) < len({(o.grid_size, tuple(o.relays.x), tuple(o.relays.y)) for o in obs})
    assert encoding_geometry.cache_bytes() == sum(lay.nbytes for lay in cached)
    encoding_geometry.set_cache_budget(1)  # below one layout: every layout is evicted ...
    assert encoding_geometry.cache_bytes() == 0 and not _cached_layouts()
    _exactly(encoding.encode_moves(obs[0])[0], golden["moves_features"][0])
    lay = encoding_geometry.layout_of(obs[0])
    assert lay.cached and not lay._cell_lists  # ... and the one in use is kept, without its cell lists


def test_empty_batch_and_versions():
    f, m = encoding.encode_moves_batch([])
    assert f.shape == (0, encoding.MOVES_DIM) and f.dtype == np.float32 and m.shape == (0, encoding.N_MOVES)
    f, m, c = encoding.encode_targets_batch([])
    assert f.shape == (0, encoding.TARGETS_DIM) and m.shape == (0, encoding.N_TARGET_ACTIONS) and c == []
    # The golden file holds these versions' numbers: a changed feature needs a new version and file.
    assert (encoding.MOVES_VERSION, encoding.TARGETS_VERSION) == ("moves-v1", "targets-v2")
    assert (encoding.MOVES_DIM, encoding.TARGETS_DIM, encoding.N_TARGET_ACTIONS) == (116, 128, 9)


@st.composite
def _variants(draw, observations):
    """A golden observation with energy, time, position, buffers and history redrawn."""
    o = draw(st.sampled_from(observations))
    rel = o.relays
    k = len(rel.id)
    fraction = st.floats(0.0, 1.0)
    buffered = [draw(fraction) * c for c in rel.capacity_bits]
    time_s = draw(st.floats(0.0, 2 * o.horizon_s))
    last = [draw(st.none() | st.floats(0.0, time_s)) for _ in range(k)]
    relays = rel.model_copy(update={"buffered_bits": buffered, "last_collected_s": last})
    position = [draw(st.integers(0, min(o.grid_size, 60) - 1)), draw(st.integers(0, min(o.grid_size, 60) - 1))]
    return o.model_copy(update={"energy_j": draw(fraction) * o.battery_j, "time_s": time_s, "relays": relays,
                                "position": position})


@pytest.fixture(scope="module")
def small_sample(golden) -> list:
    return golden.observations[::5]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_batch_equals_single_on_redrawn_observations(small_sample, data):
    """Off the golden sample too, a batch row is the observation encoded alone, bit for bit."""
    batch = [data.draw(_variants(small_sample)) for _ in range(data.draw(st.integers(1, 6)))]
    features, mask = encoding.encode_moves_batch(batch)
    t_features, t_mask, t_cands = encoding.encode_targets_batch(batch)
    for i, o in enumerate(batch):
        single, single_mask = encoding.encode_moves(o)
        _exactly(features[i], single)
        _exactly(mask[i], single_mask)
        _exactly(mask[i], encoding.move_mask(o))
        single, single_mask, cand = encoding.encode_targets(o)
        _exactly(t_features[i], single)
        _exactly(t_mask[i], single_mask)
        _exactly(t_cands[i], cand)
