"""The map-centred observation of ``dqn-map`` and its planner: content on hand-made observations,
the visit history's decay, fixed sizes on any grid and K, and the same numbers and decisions in the
env, in-process and through the service (a session, as for every episodic planner)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from planners.dqn.checkpoint import model_meta, write_model
from planners.dqn.map_encoding import (
    CHANNELS, FORGOTTEN, GLOBAL, HISTORY_DECAY, LOCAL, MAP_DIM, N_SCALARS, VisitHistory, encode_map, split_map,
)
from planners.dqn.map_env import MapMovesEnv
from planners.dqn.map_network import MapQNetwork
from planners.dqn.map_planner import DQNMapPlanner
from planners.dqn.worlds import random_world
from simulator.episode import run_episode
from simulator.moves import MOVE_ORDER
from simulator.observation import Observation
from simulator.outputs import metrics_json
from simulator.scenario import load_scenario

C = {name: i for i, name in enumerate(CHANNELS)}
H = LOCAL // 2


def hand_made(position=(4, 4), relays=((6, 4, 0.5),), spots=((2, 4),), m=9, range_cells=0.0) -> Observation:
    """An m x m world: relays (x, y, fill), safe spots, the node at ``position``."""
    k = len(relays)
    return Observation(
        grid_size=m, cell_m=100.0, time_s=3600.0, horizon_s=7200.0, slot_s=10.0, position=list(position),
        energy_j=5000.0, battery_j=10000.0, move_energy_j=100.0, hover_energy_j=80.0, park_energy_j=0.0,
        link_rate_bps=1e5, range_cells=range_cells,
        relays={"id": list(range(k)), "x": [r[0] for r in relays], "y": [r[1] for r in relays],
                "buffered_bits": [r[2] * 1e6 for r in relays], "capacity_bits": [1e6] * k,
                "collected_bits": [0.0] * k, "last_collected_s": [None] * k, "last_visited_s": [None] * k},
        safe_spots=[list(s) for s in spots], allowed_moves=["north", "east", "south", "west", "hover"],
    )


def local_at(obs: Observation, history: VisitHistory | None = None):
    features, mask = encode_map(obs, history or VisitHistory())
    assert features.shape == (MAP_DIM,) and features.dtype == np.float32 and mask.shape == (len(MOVE_ORDER),)
    return split_map(features)


def test_local_map_shows_relays_pads_border_and_the_node_at_the_centre():
    local, _, scalars = local_at(hand_made())
    assert local.shape == (len(CHANNELS), LOCAL, LOCAL) and scalars.shape == (N_SCALARS,)
    # the relay at (6, 4) is 2 east of the node at (4, 4); the pad 2 west
    assert local[C["fill"], H + 2, H] == pytest.approx(0.5)
    assert np.count_nonzero(local[C["fill"]]) == 1
    assert local[C["safe"], H - 2, H] == 1.0 and np.count_nonzero(local[C["safe"]]) == 1
    assert local[C["visits"], H, H] == 1.0 and np.count_nonzero(local[C["visits"]]) == 1
    # range 0: only the relay's own cell collects
    assert local[C["reach"], H + 2, H] == pytest.approx(math.log1p(0.5)) and np.count_nonzero(local[C["reach"]]) == 1
    # the 9x9 grid spans x 0..8, i.e. local columns H-4..H+4; outside it every channel is 0
    inside = local[C["inside"]]
    assert inside[H - 4 : H + 5, H - 4 : H + 5].all()
    assert inside.sum() == 81 and not local[:, H + 5 :, :].any() and not local[:, :, : H - 4].any()


def test_link_range_widens_the_reach_channel():
    local, _, _ = local_at(hand_made(range_cells=1.0))
    reach = local[C["reach"]]
    covered = {(H + 2 + dx, H + dy) for dx, dy in [(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)]}
    assert {tuple(c) for c in np.argwhere(reach > 0)} == covered
    assert np.allclose(reach[reach > 0], math.log1p(0.5))


def test_global_map_keeps_direction_and_counts_on_any_grid():
    for m, node, pad, relay in [(9, (4, 4), (8, 4), (0, 4)), (60, (10, 30), (59, 30), (0, 30))]:
        _, pooled, _ = local_at(hand_made(position=node, relays=(relay + (1.0,),), spots=(pad,), m=m))
        assert pooled.shape == (len(CHANNELS), GLOBAL, GLOBAL)
        safe, fill = np.expm1(pooled[C["safe"]]), np.expm1(pooled[C["fill"]])
        assert safe.sum() == pytest.approx(1.0, abs=1e-5) and fill.sum() == pytest.approx(1.0, abs=1e-5)
        # the pad lies east of the node (larger x), the relay west: rows after / before the middle
        pad_rows, relay_rows = np.nonzero(safe.sum(axis=1))[0], np.nonzero(fill.sum(axis=1))[0]
        assert pad_rows.min() >= GLOBAL // 2 and relay_rows.max() < GLOBAL // 2
        # the area of the grid in the centred (2m - 1)^2 map: m^2 cells, averaged over the pixels
        scale = ((2 * m - 1) / GLOBAL) ** 2
        assert pooled[C["inside"]].sum() * scale == pytest.approx(m * m, rel=1e-4)


def test_visit_history_decays_by_the_documented_factor():
    history = VisitHistory()
    path = [(4, 4), (5, 4), (5, 5), (4, 5)]
    for cell in path:
        local, _, _ = local_at(hand_made(position=cell), history)
    visits = local[C["visits"]]  # the node is now at (4, 5)
    for age, (x, y) in enumerate(reversed(path)):
        assert visits[H + x - 4, H + y - 5] == pytest.approx(HISTORY_DECAY**age, rel=1e-6)
    assert np.count_nonzero(visits) == len(path)
    # revisiting a cell sets it back to 1
    local, _, _ = local_at(hand_made(position=(4, 4)), history)
    assert local[C["visits"], H, H] == 1.0
    assert local[C["visits"], H + 1, H] == pytest.approx(HISTORY_DECAY**3, rel=1e-6)


def test_one_size_for_every_grid_and_relay_count():
    rng = np.random.default_rng(5)
    sizes = set()
    for _ in range(6):
        s = random_world(rng, horizon_s=3600.0)
        env = MapMovesEnv(s)
        features, info = env.reset(seed=1)
        sizes.add(features.shape)
        assert np.isfinite(features).all() and info["action_mask"].any()
    assert sizes == {(MAP_DIM,)}


def untrained_map_model(folder: Path, seed: int = 0) -> Path:
    torch.manual_seed(seed)
    net = MapQNetwork(len(MOVE_ORDER), (32,))
    stem = folder / "untrained-map"
    write_model(net, model_meta("map-moves", {"hidden": [32]}, ["tests.test_dqn_map"]), stem)
    return stem


def env_episode(scenario, seed: int, planner: DQNMapPlanner) -> tuple[list[int], dict]:
    """The whole horizon in the env, each move the network's masked argmax of the env's features."""
    from simulator.metrics import episode_metrics

    env = MapMovesEnv(scenario)
    features, info = env.reset(seed=seed, options={"world_seed": seed})
    actions = []
    while True:
        a = int(planner.net.greedy_actions(features[None], info["action_mask"].astype(bool)[None])[0])
        actions.append(a)
        features, _, term, trunc, info = env.step(a)
        if term or trunc:
            return actions, episode_metrics(env.sim)


def short_diurnal(horizon_s: float = 4000.0, seed: int = 2):
    s = load_scenario(Path(__file__).parents[1] / "scenarios" / "diurnal.yaml")
    return s.model_copy(update={"horizon_s": horizon_s}).with_seed(seed)


def test_env_and_planner_play_the_same_episode(tmp_path):
    planner = DQNMapPlanner(model=untrained_map_model(tmp_path))
    s = short_diurnal()
    actions, env_metrics = env_episode(s, 2, planner)
    sim, metrics = run_episode(s, planner, record=False)
    assert len(actions) > 50 and len(set(actions)) > 1
    assert metrics == env_metrics
    again = run_episode(s, planner, record=False)[1]  # reset clears the history: the same again
    assert metrics_json(again) == metrics_json(metrics)


def test_batch_answers_as_fresh_planners_and_leaves_the_history(tmp_path):
    planner = DQNMapPlanner(model=untrained_map_model(tmp_path, seed=3))
    observations = [hand_made(position=(x, y)) for x in range(9) for y in range(0, 9, 4)]
    planner.decide(observations[3])
    grid = planner.history.grid.copy()
    batch = planner.decide_batch(observations)
    assert np.array_equal(planner.history.grid, grid)  # the batch left the planner's own history alone
    fresh = []
    for o in observations:
        planner.reset()
        fresh.append(planner.decide(o).move)
    assert [d.move for d in batch] == fresh
    assert len({d.move for d in batch}) > 1


def test_a_moves_model_is_refused_with_the_file_named(tmp_path):
    from planners.dqn.checkpoint import CheckpointError
    from service.testing import untrained_dqn_model

    stem = untrained_dqn_model(tmp_path)
    with pytest.raises(CheckpointError, match="untrained.json.*'moves' model"):
        DQNMapPlanner(model=stem)


@pytest.mark.xdist_group("service")
def test_service_session_answers_as_in_process(tmp_path):
    import json

    from service.testing import ServiceProcess
    from simulator.app.remote import RemotePlanner

    model = untrained_map_model(tmp_path, seed=1)
    env = {"COLLECTOR_SIM_PLANNERS": '["greedy"]',
           "COLLECTOR_SIM_EXTRA_PLANNERS": json.dumps({"dqn-map": "planners.dqn.map_planner:DQNMapPlanner"}),
           "COLLECTOR_SIM_PLANNER_MODELS": json.dumps({"dqn-map": str(model)})}
    local = DQNMapPlanner(model=model)
    s = short_diurnal(3000.0, seed=4)
    _, in_process = run_episode(s, local, record=False)
    with ServiceProcess(env=env) as svc, RemotePlanner.connect(svc.url, "dqn-map") as remote:
        assert remote.use_session  # episodic: asked through a session
        _, over_http = run_episode(s, remote, record=False)
        observations = [hand_made(position=(x, 4)) for x in range(9)]
        batch = remote.decide_batch(observations)
    assert metrics_json(over_http) == metrics_json(in_process)
    assert [d.move for d in batch] == [d.move for d in local.decide_batch(observations)]


def test_encoding_is_finite_and_bounded_at_the_extremes():
    far = hand_made(position=(0, 0), relays=tuple((x, 8, 1.0) for x in range(9)), spots=((8, 0),), range_cells=3.0)
    features, _ = encode_map(far, VisitHistory())
    assert np.isfinite(features).all() and features.min() >= -1.0
    assert features.max() <= 5.0  # the env's observation box


def test_a_large_layouts_link_coverage_is_kept_as_pairs_and_gives_the_same_channel(monkeypatch):
    """A 500 x 500 grid with 1,000 relays held a dense (cells, K) matrix of 1 GB (a review found a
    4.3 GB peak); above DENSE_COVERAGE_LIMIT the coverage is the (cell, relay) pairs of the range
    disks, and the coverage channel is the matrix product's to float32 rounding."""
    from planners.dqn import map_encoding
    from planners.dqn.encoding_geometry import Layout

    rng = np.random.default_rng(7)
    m, k = 30, 12
    lay = Layout(m, tuple(int(v) for v in rng.integers(0, m, k)), tuple(int(v) for v in rng.integers(0, m, k)),
                 ((0, 0),), 2.5)
    fill = rng.random(k).astype(np.float32)
    dense = map_encoding._Static(lay)
    monkeypatch.setattr(map_encoding, "DENSE_COVERAGE_LIMIT", 0)
    sparse = map_encoding._Static(lay)
    assert dense.pairs is None and sparse.coverage is None
    cell, relay = sparse.pairs
    assert len(cell) == int(dense.coverage.sum()) < m * m * k / 10
    summed = np.bincount(cell, weights=fill[relay], minlength=m * m)
    assert np.allclose(summed, dense.coverage @ fill, rtol=1e-6, atol=1e-7)
    # and the encoder's channels from either: the same to float32 rounding
    from service.testing import sample_observations

    obs = sample_observations(count=4, horizon_s=3000)[-1]  # buffers filled by then
    lay = map_encoding.layout_of(obs)
    visits = np.zeros((lay.m, lay.m), dtype=np.float32)
    monkeypatch.setattr(map_encoding, "DENSE_COVERAGE_LIMIT", 10**12)
    a = map_encoding._grid_channels(obs, map_encoding._Static(lay), visits)
    monkeypatch.setattr(map_encoding, "DENSE_COVERAGE_LIMIT", 0)
    b = map_encoding._grid_channels(obs, map_encoding._Static(lay), visits)
    assert a[4].any() and np.allclose(a, b, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("m, range_cells", [(200, 0.0), (230, 1.5), (260, 3.0)])
def test_a_large_grid_encodes_from_its_nonzero_cells_as_the_dense_map_does(m, range_cells):
    from planners.dqn import map_encoding as me
    from planners.dqn.encoding_geometry import layout_of

    rng = np.random.default_rng(m)
    flat = rng.choice(m * m, size=40, replace=False)
    cells = [(int(c % m), int(c // m)) for c in flat]
    relays = [(x, y, float(rng.uniform(0.0, 1.0))) for x, y in cells[:30]]  # some near the border
    history, near_relay = VisitHistory(), 0
    for position in [cells[35], (0, 0), (m - 1, 3), cells[36], (m // 2, m - 2), (cells[0][0] + 2, cells[0][1])]:
        obs = hand_made(position=position, relays=relays, spots=cells[30:33], m=m, range_cells=range_cells)
        visits = history.visit(obs)
        st = me._static(layout_of(obs))
        assert m >= me.SPARSE_FROM and st.pairs is not None
        grid = me._grid_channels(obs, st, visits)
        local, pooled = me._sparse_maps(obs, st, history)
        np.testing.assert_allclose(local, me._local(grid, *position), atol=1e-6)
        np.testing.assert_allclose(pooled, me._global(grid, st, *position), rtol=1e-5, atol=1e-6)
        assert pooled[C["fill"]].sum() > 0 and local[C["inside"]].sum() > 0
        near_relay += int(local[C["fill"]].any())
    assert near_relay and history.grid.astype(bool).sum() == 6  # a relay in a local map; a trail of visits


def test_the_visit_history_lists_its_cells_above_forgotten_and_forgets_decayed_ones():
    history, m = VisitHistory(), 9
    path = [(x, y) for x in range(m) for y in (range(m) if x % 2 == 0 else range(m - 1, -1, -1))]
    for step in range(1200):  # over a thousand decisions: the first cells decay to exactly 0
        history.visit(hand_made(position=path[step % len(path)] if step < 40 else (4, 4), m=m))
        if step in (0, 39, 500, 1199):
            cells, values = history.nonzero()
            flat = history.grid.reshape(-1)
            assert sorted(cells.tolist()) == np.flatnonzero(flat >= FORGOTTEN).tolist()
            assert np.array_equal(values, flat[cells])
    assert history.nonzero()[0].tolist() == [4 * m + 4] and len(history._seen) == 1
    assert np.count_nonzero(history.grid) == 41  # the dense grid still holds subnormal traces of the 40
