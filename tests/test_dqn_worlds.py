"""Generated worlds: every documented axis varies, every world is valid, deterministic by seed,
paper-reward thresholds by the shipped rule, and the validation and test families are fixed lists
that share no world with each other."""

from collections import Counter

import numpy as np
import pytest

from planners.dqn.worlds import DATA_SHARE, ENERGY_MARGIN, FAMILY_SEEDS, random_world, world_family
from simulator.energy import hover_energy_j, move_energy_j, park_energy_j
from simulator.scenario import load_scenario, parse_scenario


@pytest.fixture(scope="module")
def worlds():
    return [random_world(np.random.default_rng(seed)) for seed in range(200)]


@pytest.mark.parametrize("seed", range(12))
def test_world_thresholds_follow_the_rule(seed):
    w = random_world(np.random.default_rng(seed), hover=seed % 2 == 0)
    move = move_energy_j(w)
    assert w.reward.energy_threshold_j == pytest.approx(ENERGY_MARGIN * move, abs=1e-3)
    assert move < w.reward.energy_threshold_j
    if w.mobile.platform.type == "uav":
        assert w.reward.energy_threshold_j < hover_energy_j(w)  # cruising frugal, hovering in the air not
    assert park_energy_j(w) <= w.reward.energy_threshold_j  # a parked slot is frugal
    budget = w.link.rate_bps * w.slot_s
    assert w.reward.data_threshold_bits == pytest.approx(DATA_SHARE * budget, abs=1e-3)
    assert 0 < w.reward.data_threshold_bits < budget


def test_rule_matches_the_shipped_uav_scenarios():
    for name in ("diurnal", "migration", "burst", "static", "large"):
        s = load_scenario(f"scenarios/{name}.yaml")
        assert ENERGY_MARGIN * move_energy_j(s) == pytest.approx(s.reward.energy_threshold_j, rel=0.01)
        assert DATA_SHARE * s.link.rate_bps * s.slot_s == pytest.approx(s.reward.data_threshold_bits)


def test_worlds_are_deterministic_by_seed():
    a = random_world(np.random.default_rng(7))
    b = random_world(np.random.default_rng(7))
    c = random_world(np.random.default_rng(8))
    assert a == b
    assert a != c


def test_every_axis_varies_over_its_documented_range(worlds):
    platforms = Counter(w.mobile.platform.type for w in worlds)
    assert platforms["uav"] > 60 and platforms["ugv"] > 60
    hover = sum("hover" in {m.value for m in w.moves} for w in worlds)
    assert 60 < hover < 140
    assert {0.0, 1.0, 1.5, 2.0, 3.0} <= {w.link.range_cells for w in worlds}
    k = [w.relay_count for w in worlds]
    assert min(k) == 2 and max(k) >= 40
    grid = [w.grid.size for w in worlds]
    assert min(grid) <= 9 and max(grid) >= 50
    rates = [w.link.rate_bps for w in worlds]
    buffers = [w.relays.buffer_bits for w in worlds]
    assert max(rates) / min(rates) > 10 and max(buffers) / min(buffers) > 10
    slots = [w.slot_s for w in worlds]
    assert min(slots) < 10 and max(slots) > 60  # fast UAVs on small cells to slow robots on large ones
    fills = [w.mobile.battery_j / move_energy_j(w) for w in worlds]
    assert min(fills) >= 50 - 1e-6 and max(fills) <= 600 + 1e-6 and max(fills) / min(fills) > 5
    profiles = Counter(c.traffic.profile for w in worlds for c in w.clusters)
    assert set(profiles) == {"constant", "diurnal", "bursty", "piecewise"}
    assert any(c.active_from_s > 0 for w in worlds for c in w.clusters)
    assert {0.0, 1.0} <= {w.migration.rate_per_node_per_h for w in worlds}


def test_every_world_is_a_valid_scenario_that_round_trips(worlds):
    for w in worlds[:50]:
        assert parse_scenario(w.model_dump(mode="json"), "again") == w


def test_families_are_fixed_named_and_disjoint():
    val, test = world_family("validation", 20), world_family("test", 20)
    assert world_family("validation", 20) == val
    assert [w.name for w in val] == [f"validation-{i:03d}" for i in range(20)]
    strip = lambda w: w.model_copy(update={"name": "x"})  # noqa: E731
    assert not {strip(w).model_dump_json() for w in val} & {strip(w).model_dump_json() for w in test}
    assert len(set(FAMILY_SEEDS.values())) == len(FAMILY_SEEDS)
    assert Counter(w.mobile.platform.type for w in val + test).keys() == {"uav", "ugv"}
    with pytest.raises(ValueError, match="family"):
        world_family("training", 3)
