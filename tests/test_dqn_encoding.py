"""The fast (vectorised, per-layout-tabulated) DQN encoders give the reference encoders' numbers.

The shipped models were trained on ``tests/dqn_reference_encoding.py`` (the pre-vectorisation code,
frozen): features must match it to float32 rounding, masks and candidates exactly, one observation
at a time and in batches (one layout, mixed layouts), on observations recorded from real simulator
runs of every shipped scenario and of random training worlds, plus perturbed copies of them
(low energy, never-collected relays, no hover, odd times) that reach the rarer branches.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import tests.dqn_reference_encoding as ref
from planners.dqn import encoding as fast
from planners.dqn.worlds import random_world
from planners.greedy import GreedyPlanner
from planners.random_walk import RandomPlanner
from simulator.model import Simulation
from simulator.moves import Move
from simulator.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = sorted((ROOT / "scenarios").glob("*.yaml"))


def _record(scenario, planner, count: int) -> list:
    seen: list = []
    inner = planner

    class Recorder(type(inner)):
        def act(self, obs):
            seen.append(obs)
            return inner.act(obs)

    rec = Recorder.__new__(Recorder)
    rec.__dict__ = inner.__dict__
    Simulation(scenario, rec, record=False).run()
    step = max(1, len(seen) // count)
    return seen[::step][:count]


def _perturbed(obs, rng: np.random.Generator) -> list:
    """Copies of an observation that exercise the energy guard, missing history and move sets."""
    rel = obs.relays
    out = []
    for frac in (0.0, 0.002, 0.01, 0.05):
        out.append(obs.model_copy(update={"energy_j": obs.battery_j * frac}))
    never = rel.model_copy(update={"last_collected_s": [None] * len(rel.id)})
    out.append(obs.model_copy(update={"relays": never, "time_s": float(rng.uniform(0, 2 * obs.horizon_s))}))
    empty = rel.model_copy(update={"buffered_bits": [0.0] * len(rel.id)})
    out.append(obs.model_copy(update={"relays": empty}))
    moves = [m for m in obs.allowed_moves if m is not Move.hover] or [Move.north]
    out.append(obs.model_copy(update={"allowed_moves": moves, "energy_j": obs.battery_j * 0.01}))
    out.append(obs.model_copy(update={"rx_j_per_bit": 0.0, "hover_energy_j": 0.0, "move_energy_j": 0.0}))
    return out


@pytest.fixture(scope="module")
def observations() -> list:
    rng = np.random.default_rng(7)
    obs: list = []
    for path in SCENARIOS:
        s = load_scenario(path)
        s = s.model_copy(update={"horizon_s": min(s.horizon_s, 6 * 3600.0)})
        obs += _record(s, GreedyPlanner(), 40)
        obs += _record(s, RandomPlanner(seed=3), 20)
    for i in range(8):
        w = random_world(rng, horizon_s=3 * 3600.0, hover=bool(i % 3))
        obs += _record(w, GreedyPlanner() if i % 2 else RandomPlanner(seed=i), 25)
    extra = []
    for o in obs[:: 7]:
        extra += _perturbed(o, rng)
    return obs + extra


def _same_moves(a, b):
    fa, ma = a
    fb, mb = b
    assert fa.dtype == fb.dtype == np.float32 and fa.shape == fb.shape
    np.testing.assert_allclose(fa, fb, rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(ma, mb)


def test_observations_cover_the_branches(observations):
    """The sample reaches what the comparison must cover (else the test proves little)."""
    masks = np.array([ref.move_mask(o) for o in observations])
    assert len(observations) > 500
    assert (~masks).any() and masks.all(axis=1).any()
    assert len({len(o.relays) for o in observations}) > 3
    assert any(len(o.relays) > fast.RELAY_SLOTS for o in observations)
    assert any(o.range_cells == 0 for o in observations) or any(o.range_cells > 1 for o in observations)
    assert any(None in o.relays.last_collected_s for o in observations)
    t = [ref.encode_targets(o)[1] for o in observations]
    assert any(not m[1:].any() for m in t) and any(m[1:].all() for m in t)


def test_single_matches_reference(observations):
    for o in observations:
        _same_moves(fast.encode_moves(o), ref.encode_moves(o))
        np.testing.assert_array_equal(fast.move_mask(o), ref.move_mask(o))
        fa, ma, ca = fast.encode_targets(o)
        fb, mb, cb = ref.encode_targets(o)
        assert fa.dtype == np.float32 and fa.shape == fb.shape
        np.testing.assert_allclose(fa, fb, rtol=1e-6, atol=1e-6)
        np.testing.assert_array_equal(ma, mb)
        np.testing.assert_array_equal(ca, cb)


@pytest.mark.parametrize("shuffle", [False, True])
def test_batch_matches_reference(observations, shuffle):
    """Batches of one layout and of mixed layouts (shuffled), row for row."""
    obs = list(observations)
    if shuffle:
        np.random.default_rng(1).shuffle(obs)
    for start in range(0, len(obs), 97):
        chunk = obs[start : start + 97]
        f, m = fast.encode_moves_batch(chunk)
        assert f.shape == (len(chunk), fast.MOVES_DIM) and m.shape == (len(chunk), fast.N_MOVES)
        for i, o in enumerate(chunk):
            _same_moves((f[i], m[i]), ref.encode_moves(o))
        f, m, c = fast.encode_targets_batch(chunk)
        assert len(c) == len(chunk)
        for i, o in enumerate(chunk):
            fb, mb, cb = ref.encode_targets(o)
            np.testing.assert_allclose(f[i], fb, rtol=1e-6, atol=1e-6)
            np.testing.assert_array_equal(m[i], mb)
            np.testing.assert_array_equal(c[i], cb)


def test_empty_batch_and_versions():
    f, m = fast.encode_moves_batch([])
    assert f.shape == (0, fast.MOVES_DIM) and m.shape == (0, fast.N_MOVES)
    f, m, c = fast.encode_targets_batch([])
    assert f.shape == (0, fast.TARGETS_DIM) and c == []
    assert (fast.MOVES_VERSION, fast.TARGETS_VERSION) == (ref.MOVES_VERSION, ref.TARGETS_VERSION)
    assert (fast.MOVES_DIM, fast.TARGETS_DIM) == (ref.MOVES_DIM, ref.TARGETS_DIM)


def test_layouts_too_big_to_tabulate_are_encoded_directly(observations, monkeypatch):
    """A layout over TABLE_LIMIT (a foreign observation may claim any grid) takes the original
    per-observation code, alone or mixed into a batch with tabulated ones: same numbers."""
    obs = observations[::4]
    sizes = [o.grid_size ** 2 * (len(o.relays.id) + 1) for o in obs]
    limit = int(np.median(sizes))
    monkeypatch.setattr(fast, "TABLE_LIMIT", limit)
    assert any(s > limit for s in sizes) and any(s <= limit for s in sizes)
    f, m = fast.encode_moves_batch(obs)
    tf, tm, tc = fast.encode_targets_batch(obs)
    for i, o in enumerate(obs):
        _same_moves((f[i], m[i]), ref.encode_moves(o))
        _same_moves(fast.encode_moves(o), ref.encode_moves(o))
        np.testing.assert_array_equal(fast.move_mask(o), ref.move_mask(o))
        fb, mb, cb = ref.encode_targets(o)
        np.testing.assert_allclose(tf[i], fb, rtol=1e-6, atol=1e-6)
        np.testing.assert_array_equal(tm[i], mb)
        np.testing.assert_array_equal(tc[i], cb)


def test_a_huge_grid_is_not_tabulated(observations):
    o = observations[3]
    huge = o.model_copy(update={"grid_size": 10**7})
    _same_moves(fast.encode_moves(huge), ref.encode_moves(huge))
    f, m = fast.encode_moves_batch([huge, o])
    _same_moves((f[0], m[0]), ref.encode_moves(huge))
    _same_moves((f[1], m[1]), ref.encode_moves(o))
