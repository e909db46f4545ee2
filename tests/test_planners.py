"""Static planners: never deplete on the shipped scenarios, near-optimal tours, the registry."""

from __future__ import annotations

import itertools
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from planners import make_planner, planner_names
from planners.registry import UnknownPlannerError, planner_class
from planners.tsp import solve_tour, tour_length
from simulator.episode import run_episode
from simulator.scenario import load_scenario

SCENARIOS = sorted((Path(__file__).parent.parent / "scenarios").glob("*.yaml"))
# city.yaml is the scale benchmark (a million nodes, issue 12): no single node can collect a city's
# day, so it is judged by bench/scale.py and tests/test_scale_budget.py, not by collection here.
COLLECTION_SCENARIOS = [p for p in SCENARIOS if p.stem != "city"]


@pytest.mark.parametrize("planner", ["greedy", "tsp", "lookahead"])
@pytest.mark.parametrize("path", COLLECTION_SCENARIOS, ids=lambda p: p.stem)
def test_static_planners_finish_every_shipped_scenario(path, planner):
    s = load_scenario(path)
    sim, m = run_episode(s, make_planner(planner), record=False)
    assert not m["depleted"]
    assert m["end_time_s"] == s.horizon_s
    assert m["collection_ratio"] > 0.5
    assert m["data_generated_bits"] == m["data_collected_bits"] + m["data_dropped_bits"] + m["data_buffered_bits"]


def test_shipped_scenarios_have_a_header_comment_and_cover_the_brief():
    names = {p.stem for p in SCENARIOS}
    assert {"diurnal", "static", "migration", "burst", "large", "paper"} <= names
    for p in SCENARIOS:
        assert p.read_text().startswith("# "), p
    large = load_scenario(Path(SCENARIOS[0]).parent / "large.yaml")
    assert large.relay_count >= 50 and large.grid.size == 50
    assert sum(c.nodes * c.count for c in large.clusters) >= 1000
    paper = load_scenario(Path(SCENARIOS[0]).parent / "paper.yaml")
    assert [m.value for m in paper.moves] == ["north", "east", "south", "west"]


def brute_force_length(cells) -> int:
    first, rest = 0, range(1, len(cells))
    return min(tour_length(cells, [first, *perm]) for perm in itertools.permutations(rest))


@pytest.mark.parametrize("n", [4, 5, 6, 7, 8])
def test_tsp_tour_within_one_percent_of_the_optimum(n):
    rng = np.random.default_rng(n)
    for _ in range(5):
        cells = [tuple(map(int, c)) for c in rng.integers(0, 30, size=(n, 2))]
        tour = solve_tour(cells)
        assert sorted(tour) == list(range(n))
        assert tour_length(cells, tour) <= 1.01 * brute_force_length(cells)


def test_tsp_is_deterministic_above_the_exact_limit():
    rng = np.random.default_rng(7)
    cells = [tuple(map(int, c)) for c in rng.integers(0, 50, size=(30, 2))]
    assert solve_tour(cells) == solve_tour(cells)


def test_tsp_resolves_when_the_relay_set_changes():
    s = load_scenario(SCENARIOS[0].parent / "migration.yaml")
    tsp = make_planner("tsp")
    run_episode(s.model_copy(update={"horizon_s": 7 * 3600.0}), tsp, record=False)
    assert len(tsp._tours) == 2  # six relays, then seven once the new cluster appears


def test_registry_lists_builtins_and_rejects_unknown_names():
    assert {"greedy", "tsp", "random"} <= set(planner_names())
    with pytest.raises(UnknownPlannerError, match="available"):
        make_planner("no-such-planner")


def test_third_party_planners_are_found_through_entry_points(tmp_path, monkeypatch):
    pkg = tmp_path / "myplanner.py"
    pkg.write_text(
        textwrap.dedent(
            """
            from planners.base import Planner
            from planners.navigation import decision
            from simulator.moves import Move

            class Stay(Planner):
                name = "stay"
                description = "always hovers"

                def decide(self, obs):
                    return decision(Move.hover)
            """
        )
    )
    dist = tmp_path / "myplanner-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: myplanner\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[collector_sim.planners]\nstay = myplanner:Stay\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert "stay" in planner_names()
    assert planner_class("stay").description == "always hovers"
    sys.modules.pop("myplanner", None)


NO_HOVER_RANGE_0 = {  # a ground robot that must move every slot and collect on the relay's own cell
    "name": "no-hover", "seed": 2, "horizon_s": 900.0, "grid": {"size": 6, "cell_m": 100.0},
    "clusters": [{"nodes": 6, "radius_m": 60.0, "traffic": {"profile": "constant", "rate": 0.2417}}],
    "relays": {"buffer_bits": 50000}, "link": {"rate_bps": 2000.0, "range_cells": 0.0},
    "mobile": {"platform": {"type": "ugv", "speed_mps": 5.0}, "battery_j": 25000.0, "start": [0, 0],
               "recharge_power_w": 2000.0},
    "safe_spots": [[0, 0]], "moves": ["north", "east", "south", "west"],
    "reward": {"data_threshold_bits": 1000.0, "energy_threshold_j": 1300.0},
}


@pytest.mark.parametrize("planner", ["greedy", "tsp", "lookahead"])
@pytest.mark.parametrize("seed", range(2, 8))
def test_no_depletion_when_collecting_again_means_stepping_off_and_back(planner, seed):
    """Without hover a dwell slot is a move away from the relay: the energy guard must count it
    (greedy and tsp depleted on this world before it did)."""
    from simulator.scenario import parse_scenario

    s = parse_scenario(NO_HOVER_RANGE_0, "no-hover").with_seed(seed)
    sim, m = run_episode(s, make_planner(planner), record=False)
    assert not m["depleted"] and m["data_collected_bits"] > 0


def test_tsp_follows_its_tour_instead_of_turning_round_on_relays_passed_by():
    """Regression: with the anchor at the relay visited last, passing a relay could turn the
    tour round; on large.yaml seed 9 the node flew between two such relays all day (6% collected,
    450 recharges)."""
    s = load_scenario(Path(__file__).parent.parent / "scenarios" / "large.yaml").with_seed(9)
    _, m = run_episode(s, make_planner("tsp"), record=False)
    assert m["collection_ratio"] > 0.9 and m["recharges"] < 60


def test_a_copy_with_another_range_gets_its_own_layout_and_headings():
    """The layout's shortcut for an observation holding the previous one's lists also checks the
    range: a copy that only changes ``range_cells`` is planned with its own radius."""
    from planners.navigation import head_for_relay, heading_to, layout, relay_in_range
    from simulator.model import Simulation

    scenario = load_scenario("scenarios/diurnal.yaml")
    obs = Simulation(scenario, record=False).begin()
    wide = obs.model_copy(update={"range_cells": 9.0})
    assert layout(obs) is not layout(wide) and layout(wide).radius == 9.0
    for o in (obs, wide, obs):
        for i in range(len(o.relays)):
            ref = heading_to(o, o.relays.x[i], o.relays.y[i], o.range_cells, "relay")
            assert head_for_relay(o, i) is ref or head_for_relay(o, i) == ref
    assert relay_in_range(wide) is not None  # nine cells reach a relay from the start


def test_the_range_table_is_the_disks_and_nearly_equal_radii_share_one():
    import math

    from planners import navigation as nav

    def by_definition(radius):  # the disk's points a^2 + b^2 <= r^2, the most moves each one saves
        big = int(math.floor(radius + 1e-9))
        pts = [(a, b) for a in range(big + 1) for b in range(big + 1) if a * a + b * b <= radius * radius + 1e-9]
        return big, tuple(tuple(max(min(a, dx) + min(b, dy) for a, b in pts) for dy in range(big + 1))
                          for dx in range(big + 1))

    for radius in (0.0, 0.5, 1.0, 1.5, 2.9999999999, 3.0, 7.3, 12.25, 19.999999999, 20.0):
        assert nav.reduction_table(radius) == by_definition(radius)
    nav._reduction_table.cache_clear()
    for i in range(256):  # a batch of 256 radii near 20 built 256 tables, 7-8 s (a review found it)
        nav.reduction_table(20.0 - i * 1e-4)
    assert nav._reduction_table.cache_info().currsize <= 2
