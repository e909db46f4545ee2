"""Random training worlds: deterministic by seed, and paper-reward thresholds by the shipped rule
(a cruising slot is frugal, hovering in the air is not; a small share of a slot's link budget is
"enough data")."""

import numpy as np
import pytest

from planners.dqn.worlds import DATA_SHARE, ENERGY_MARGIN, random_world
from simulator.energy import hover_energy_j, move_energy_j, park_energy_j
from simulator.scenario import load_scenario


@pytest.mark.parametrize("seed", range(12))
def test_world_thresholds_follow_the_rule(seed):
    w = random_world(np.random.default_rng(seed), hover=seed % 2 == 0)
    move = move_energy_j(w)
    assert w.reward.energy_threshold_j == pytest.approx(ENERGY_MARGIN * move, abs=1e-3)
    assert move < w.reward.energy_threshold_j < hover_energy_j(w)  # cruising frugal, hovering in the air not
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
