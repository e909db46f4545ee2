"""The SimPy model at exact simulated times, on hand-made deterministic traffic."""

from __future__ import annotations

import math

import numpy as np
import pytest

from simulator.metrics import episode_metrics
from simulator.observation import Observation
from simulator.traffic import build_traffic
from tests.conftest import plan_with_arrivals

PKT = 1024


def zeng_power(v: float) -> float:
    """Zeng, Xu, Zhang 2019, eq. (12), with their Table I parameters."""
    p0, pi, utip, v0, d0, rho, s, a = 79.86, 88.63, 120.0, 4.03, 0.6, 1.225, 0.05, 0.503
    return (
        p0 * (1 + 3 * v**2 / utip**2)
        + pi * math.sqrt(math.sqrt(1 + v**4 / (4 * v0**4)) - v**2 / (2 * v0**2))
        + 0.5 * d0 * rho * s * a * v**3
    )


def test_buffers_follow_known_arrivals(clock, tiny, scripted):
    s = tiny()
    plan = plan_with_arrivals(s, {0: [10.0, 20.0, 30.5, 100.0], 1: [5.0]})
    sim = clock.sim(s, scripted(["hover"]), plan=plan)  # parked at the safe spot, never collects
    clock.advance(25.0)
    assert sim.observe().relays.buffered_bits == [2 * PKT, PKT]
    clock.advance(99.9)
    assert sim.observe().relays.buffered_bits == [3 * PKT, PKT]
    clock.advance(100.0)  # an arrival at exactly t is in the buffer at t
    assert sim.observe().relays.buffered_bits == [4 * PKT, PKT]


def test_overflow_is_dropped_and_counted(clock, tiny, scripted):
    s = tiny(relays={"buffer_bits": 3000})
    plan = plan_with_arrivals(s, {0: [1.0, 2.0, 3.0, 4.0]})
    sim = clock.sim(s, scripted(["hover"]), plan=plan)
    clock.advance(5.0)
    sim.observe()
    assert int(sim.bank.buffered_bits[0]) == 2 * PKT  # two whole packets fit in 3000 bits
    assert int(sim.bank.dropped_bits[0]) == 2 * PKT
    sim.run()
    m = episode_metrics(sim)
    assert m["data_dropped_bits"] == 2 * PKT
    assert m["data_generated_bits"] == m["data_collected_bits"] + m["data_dropped_bits"] + m["data_buffered_bits"]


def test_energy_after_moves_matches_propulsion_model(clock, tiny, scripted):
    s = tiny()
    sim = clock.sim(s, scripted(["east", "east", "north", "hover"]))
    slot = s.grid.cell_m / 10.0
    clock.advance(3 * slot + 0.5)
    expected = s.mobile.battery_j - 3 * zeng_power(10.0) * slot
    assert sim.energy_j == pytest.approx(expected, rel=1e-12)
    assert sim.position == (2, 1)
    clock.advance(4 * slot + 0.5)  # hovering away from a safe spot costs hover power
    assert sim.energy_j == pytest.approx(expected - zeng_power(0.0) * slot, rel=1e-12)
    assert zeng_power(0.0) > zeng_power(10.0)  # a rotary-wing UAV spends more hovering than cruising


def test_recharge_takes_time_at_the_recharge_power(clock, tiny, scripted):
    s = tiny()
    planner = scripted(["east", "west", "hover", "hover"])
    sim = clock.sim(s, planner)
    sim.run()
    slot = 10.0
    spent = 2 * zeng_power(10.0) * slot
    third = planner.seen[2]
    assert third.time_s == pytest.approx(2 * slot + spent / s.mobile.recharge_power_w, rel=1e-12)
    assert third.energy_j == pytest.approx(s.mobile.battery_j)
    assert sim.recharges == 1  # parking afterwards does not start new sessions
    assert sim.trace.action[2] == "recharge"


def test_parking_draws_from_the_charger_not_the_battery(clock, tiny, scripted):
    s = tiny()
    sim = clock.sim(s, scripted(["hover"]))
    sim.run()
    assert sim.energy_j == s.mobile.battery_j
    assert sim.energy_used_j == pytest.approx(sim.slots * 5.0 * 10.0)  # park_w * slot
    assert sim.recharges == 0


def test_off_grid_moves_are_refused_and_paid(clock, tiny, scripted):
    s = tiny(mobile={"start": [0, 2]})
    sim = clock.sim(s, scripted(["west"] * 3 + ["east"]))
    clock.advance(30.5)
    assert sim.position == (0, 2)
    assert sim.refused_moves == 3
    assert sim.energy_j == pytest.approx(s.mobile.battery_j - 3 * sim.move_j)
    assert sim.trace.refused[:3] == [True, True, True]
    assert sim.distance_m == 0.0
    clock.advance(40.5)
    assert sim.position == (1, 2) and sim.trace.refused[3] is False


def test_depletion_ends_the_episode_with_r_finish(tiny, scripted):
    s = tiny(mobile={"battery_j": 5000.0})
    from simulator.model import Simulation

    sim = Simulation(s, scripted(["north"])).run()
    assert sim.depleted and sim.done
    assert sim.energy_j == 0.0
    assert min(sim.trace.energy_j) >= 0.0
    assert sim.slots == math.ceil(5000.0 / sim.move_j)  # the 4th move cannot be completed
    assert sim.trace.reward[-1] <= s.reward.r_finish + max(s.reward.r_ed, s.reward.r_sd, s.reward.r_ee)
    m = episode_metrics(sim)
    assert m["depleted"] is True
    assert m["end_time_s"] == pytest.approx(sim.slots * 10.0)
    assert m["energy_used_j"] == pytest.approx(5000.0)
    assert int(sim.trace.buffered[-1].sum()) == m["data_buffered_bits"] > 0  # the depletion row's buffers are its own


def test_reaching_zero_on_a_safe_spot_is_not_a_failure(tiny, scripted):
    from simulator.model import Simulation

    probe = Simulation(tiny(), scripted(["hover"]))
    sim = Simulation(tiny(mobile={"battery_j": 2 * probe.move_j}), scripted(["east", "west", "hover"])).run()
    assert not sim.depleted
    assert sim.recharges == 1


def test_migration_switches_the_receiving_relay(tiny):
    s = tiny(migration={"rate_per_node_per_h": 20.0}, horizon_s=3600.0)
    plan = build_traffic(s)
    assert plan.migrations > 0
    node = int(np.flatnonzero(np.diff(plan.switch_start))[0])
    t_switch = plan.switch_time[plan.switch_start[node]]
    before, after = plan.cluster_of(node, t_switch - 1e-6), plan.cluster_of(node, t_switch + 1e-6)
    assert before != after
    mine = plan.arrival_node == node
    for t, r in zip(plan.arrival_time[mine], plan.arrival_relay[mine]):
        assert r == plan.cluster_of(node, t)


def test_collection_at_link_rate_from_the_fullest_relay_in_range(clock, tiny, scripted):
    # Both relays in range of [2, 4] with range 2; link budget 50 kbit per slot.
    s = tiny(link={"rate_bps": 5000.0, "range_cells": 2.0}, mobile={"start": [2, 4]})
    plan = plan_with_arrivals(s, {0: [1.0 + i * 0.1 for i in range(60)], 1: [1.0 + i * 0.1 for i in range(30)]})
    sim = clock.sim(s, scripted(["hover"]), plan=plan)
    clock.advance(10.5)
    assert sim.trace.relay[0] == 0 and sim.trace.bits[0] == 50_000
    assert int(sim.bank.buffered_bits[0]) == 60 * PKT - 50_000
    clock.advance(20.5)
    # relay 0 now holds 11,440 bits, relay 1 30,720: the fuller one is served
    assert sim.trace.relay[1] == 1 and sim.trace.bits[1] == 30 * PKT
    assert sim.visits == [1, 1]


def test_simulator_observations_pass_validation(tiny):
    from planners import make_planner
    from simulator.model import Simulation

    seen = []
    greedy = make_planner("greedy")

    class Spy:
        def act(self, obs):
            seen.append(obs)
            return greedy.act(obs)

    Simulation(tiny(horizon_s=300.0), Spy()).run()
    assert seen
    for obs in seen[::5]:
        again = Observation.model_validate_json(obs.model_dump_json())
        assert again == obs


def test_reward_follows_the_threshold_table(tiny):
    from planners import make_planner
    from simulator.model import Simulation

    s = tiny(horizon_s=3600.0, link={"rate_bps": 2000.0, "range_cells": 0.0})
    sim = Simulation(s, make_planner("greedy")).run()
    r = s.reward
    rows = [i for i, a in enumerate(sim.trace.action) if a != "recharge"]
    seen_kinds = set()
    for i in rows:
        action, bits, x, y = sim.trace.action[i], sim.trace.bits[i], sim.trace.x[i], sim.trace.y[i]
        on_pad = (x, y) in sim.safe and action == "hover"
        cost = sim.park_j if on_pad else (sim.hover_j if action == "hover" else sim.move_j)
        used = cost + bits * s.mobile.rx_j_per_bit
        data, frugal = bits >= r.data_threshold_bits, used <= r.energy_threshold_j
        expected = (r.r_ed if frugal else r.r_sd) if data else (r.r_ee if frugal else r.r_ne)
        if bits == 0 and action != "hover":
            expected += r.r_move
        seen_kinds.add((data, frugal))
        assert sim.trace.reward[i] == pytest.approx(expected), i
    assert len(seen_kinds) >= 2
    assert sim.total_reward == pytest.approx(sum(sim.trace.reward))


def test_parked_on_a_pad_in_a_relays_range_the_battery_pays_reception_and_the_pad_tops_it_up(tiny, scripted):
    from simulator.model import Simulation

    s = tiny(clusters=[{"relay": [1, 0], "nodes": 5, "radius_m": 50.0, "traffic": {"profile": "constant", "rate": 1.0}}],
             link={"range_cells": 1.0}, mobile={"rx_j_per_bit": 1e-4})
    sim = Simulation(s, scripted(["hover"])).run()
    m = episode_metrics(sim)
    rx = m["mobile_rx_energy_j"]
    assert m["data_collected_bits"] > 0 and rx > 0 and sim.energy_j == s.mobile.battery_j
    assert m["recharge_time_s"] == pytest.approx(rx / s.mobile.recharge_power_w, abs=1e-3)  # (metrics: 3 decimals)
    assert "recharge" in set(sim.trace.action) and m["recharges"] == 1  # one charging session while parked
    assert m["energy_used_j"] == pytest.approx(m["slots"] * s.mobile.platform.park_w * s.slot_s + rx)


def test_a_recharge_row_shows_the_buffers_at_its_own_time(clock, tiny, scripted):
    s = tiny(mobile={"recharge_power_w": 10.0})  # two UAV moves (2.5 kJ) take about 250 s to refill
    plan = plan_with_arrivals(s, {0: [5.0, 100.0]})
    sim = clock.sim(s, scripted(["east", "west", "hover"]), plan=plan)
    clock.advance(s.horizon_s)
    rows = [i for i, a in enumerate(sim.trace.action) if a == "recharge"]
    assert rows and sim.trace.time_s[rows[0]] > 200.0
    assert int(sim.trace.buffered[rows[0]].sum()) == 2 * PKT  # the packet of t = 100 s, mid-recharge, is in


def test_many_short_slots_do_not_drift_past_the_horizon(tiny, scripted):
    from simulator.model import Simulation

    s = tiny(horizon_s=5100.0, grid={"cell_m": 1.0})  # 0.1 s slots: a running sum loses the last of 51,000
    assert s.slot_s == 0.1
    m = episode_metrics(Simulation(s, scripted(["hover"]), record=False).run())
    assert m["slots"] == 51_000 and m["end_time_s"] == 5100.0
    slow = tiny(horizon_s=1_998_000.0, grid={"cell_m": 33.3}, mobile={"platform": {"type": "uav", "speed_mps": 1.0}},
                clusters=[{**c, "traffic": {"profile": "constant", "rate": 1e-4}} for c in tiny().model_dump()["clusters"]])
    sim = Simulation(slow, scripted(["hover"]), record=False).run()  # the sum overshoots the horizon by 2e-6 s
    m = episode_metrics(sim)  # it raised in the relays' sync past the horizon (a review found it)
    assert m["slots"] == 60_000 and m["end_time_s"] == 1_998_000.0 and sim.env.now == 1_998_000.0
