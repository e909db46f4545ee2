"""The lookahead planner: its choice equals a plain brute force over every stop sequence, it parks
when nothing is worth the energy, it never depletes, it is deterministic, and it can be served."""

from __future__ import annotations

import math
from itertools import permutations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planners.dqn.worlds import random_world
from planners.lookahead import LookaheadPlanner
from planners.navigation import layout, nearest_safe_steps, steps_into_range
from planners.registry import make_planner
from simulator.episode import run_episode
from simulator.observation import Observation
from simulator.outputs import write_episode
from simulator.scenario import parse_scenario
from tests.conftest import TINY, deep_update

MOVES = ["north", "east", "south", "west", "hover"]


def observation(relays, position=(5, 5), *, energy=360_000.0, time=3600.0, horizon=86_400.0, size=12,
                spots=((5, 5),), range_cells=1.0, moves=MOVES, rate=250_000.0) -> Observation:
    """A UAV-like observation; relays are (x, y, buffered, capacity, last_collected_s[, collected])."""
    return Observation.model_validate({
        "grid_size": size, "cell_m": 100.0, "time_s": time, "horizon_s": horizon, "slot_s": 10.0,
        "position": list(position), "energy_j": energy, "battery_j": 360_000.0,
        "move_energy_j": 1260.0, "hover_energy_j": 1680.0, "park_energy_j": 50.0, "rx_j_per_bit": 5e-8,
        "link_rate_bps": rate, "range_cells": range_cells, "recharge_below": 1.0,
        "relays": {
            "id": list(range(len(relays))), "x": [r[0] for r in relays], "y": [r[1] for r in relays],
            "buffered_bits": [float(r[2]) for r in relays], "capacity_bits": [float(r[3]) for r in relays],
            "collected_bits": [float(r[5]) if len(r) > 5 else 0.0 for r in relays],
            "last_collected_s": [r[4] for r in relays],
            "last_visited_s": [r[4] for r in relays],
        },
        "safe_spots": [list(s) for s in spots], "allowed_moves": list(moves),
    })


# --- an independent brute force of the documented objective ----------------------------------------


def brute_force(obs: Observation, depth: int, waits, drop_weight: float, margin: float, fill: float, factor: float):
    """Score every start (now, or parked w slots at the nearest safe spot) and every ordered
    sequence of 1..depth relays with something expected, one plan at a time: the best plan's
    (first stop, starts now, score, every (first stop, starts now) that ties for the best), or
    (None, False, -inf, set())."""
    rel = obs.relays
    slot, now, left = obs.slot_s, obs.time_s, obs.horizon_s - obs.time_s
    x, y = obs.position
    r = obs.range_cells
    hover = "hover" in obs.allowed_moves
    per_slot = max(obs.move_energy_j, obs.hover_energy_j) + obs.link_rate_bps * slot * obs.rx_j_per_bit
    park = obs.park_energy_j if hover else obs.move_energy_j
    dwell_j = (min(obs.move_energy_j, obs.hover_energy_j) if r >= 1 else obs.hover_energy_j) if hover else 2 * obs.move_energy_j
    budget = obs.link_rate_bps * slot
    back = layout(obs).back
    k = len(rel.id)
    rate = []
    for i in range(k):
        since = now if rel.last_collected_s[i] is None else now - rel.last_collected_s[i]
        rate.append(rel.buffered_bits[i] / max(since, slot))
    buf, cap = rel.buffered_bits, rel.capacity_bits
    risk = [max(rate[i], (rel.collected_bits[i] + buf[i]) / max(now, slot)) * (1 + margin) for i in range(k)]
    h, spot = nearest_safe_steps(x, y, obs)

    def steps(a, b, i):
        return max(1, steps_into_range(a, b, rel.x[i], rel.y[i], r))

    longest = max(waits)
    def by_then(i):  # how long a candidate is looked at: reaching it after the longest wait
        return min((steps(x, y, i) + longest) * slot, left)

    useful = [i for i in range(k)
              if min(cap[i], buf[i] + rate[i] * by_then(i)) > 0 or buf[i] + risk[i] * by_then(i) > fill * cap[i]]
    if not useful:
        return None, False, -math.inf, set()
    at_end = [min(cap[i], buf[i] + rate[i] * left) for i in range(k)]
    held = [i for i in range(k) if at_end[i] > 0]
    edge = {i: min([back[i]] + [steps(rel.x[i], rel.y[i], j) for j in range(k) if j != i]) for i in held}
    spare = obs.energy_j - 1e-6 * obs.battery_j
    at_home = obs.energy_j - h * per_slot
    refill = obs.battery_j if at_home < obs.recharge_below * obs.battery_j else at_home
    starts = [(True, (x, y), 0.0, 0.0, spare)]
    for w in ([] if [x, y] in obs.safe_spots else [0]) + sorted(waits):
        starts.append((False, tuple(spot), (h + w) * slot, h * obs.move_energy_j + w * park, refill - 1e-6 * obs.battery_j))

    plans = []
    for is_now, (sx, sy), t0, e0, allowance in starts:
        for d in range(1, depth + 1):
            for seq in permutations(useful, d):
                t, energy, slots, bits, drops = t0, e0, 0.0, 0.0, 0.0
                px, py = sx, sy
                for i in seq:
                    travel = steps(px, py, i)
                    arrive = t + travel * slot
                    got = min(cap[i], buf[i] + rate[i] * arrive) if arrive <= left + 1e-9 else 0.0
                    dwell = max(0, math.ceil(got / budget - 1e-9) - 1)
                    drops += max(0.0, buf[i] + risk[i] * min(arrive, left) - fill * cap[i])
                    t = arrive + dwell * slot
                    energy += travel * obs.move_energy_j + dwell * dwell_j + got * obs.rx_j_per_bit
                    slots += travel + dwell
                    bits += got
                    px, py = rel.x[i], rel.y[i]
                energy += back[seq[-1]] * obs.move_energy_j
                slots += back[seq[-1]]
                end = t + back[seq[-1]] * slot
                for i in useful:
                    if i not in seq:
                        drops += max(0.0, buf[i] + risk[i] * min(end, left) - fill * cap[i])
                rest = [i for i in held if i not in seq]
                if rest:
                    tour = (factor * (sum(edge[i] for i in rest) + min(back[i] for i in held))
                            + sum(at_end[i] for i in rest) / budget) * slot
                    unfetched = 1.0 - min(1.0, max(0.0, (left - end) / max(tour, slot)))
                    drops += unfetched * sum(at_end[i] for i in rest)
                ok = bits > 0 and slots * per_slot <= allowance + 1e-9 * obs.battery_j
                if is_now and not (steps(x, y, seq[0]) + back[seq[0]]) * per_slot < spare:
                    ok = False
                plans.append((ok, seq[0], is_now, energy, end, bits, drops))
    window = min(max(p[4] for p in plans), left)
    scored = []
    for ok, lead, is_now, energy, end, bits, drops in plans:
        energy += max(0.0, window - end) / slot * park
        net = bits - drop_weight * drops
        if ok:
            scored.append((net / energy if net >= 0 else net, lead, is_now))
    if not scored:
        return None, False, -math.inf, set()
    value = max(v for v, _, _ in scored)
    ties = {(lead, is_now) for v, lead, is_now in scored if math.isclose(v, value, rel_tol=1e-12, abs_tol=1e-15)}
    return min(ties)[0], min(ties)[1], value, ties


def check_against_brute_force(obs: Observation, planner: LookaheadPlanner) -> None:
    stop, now, value = planner.plan(obs)
    b_stop, b_now, b_value, ties = brute_force(obs, planner.depth, planner.waits, planner.drop_weight,
                                               planner.inflow_margin, planner.fill_limit, planner.tour_factor)
    if b_stop is None:
        assert stop is None
        return
    assert value == pytest.approx(b_value, rel=1e-9, abs=1e-9)
    assert (stop, now) in ties
    return len(ties)


HAND_MADE = {
    "a relay next door about to overflow, the rest nearly empty": observation(
        [(7, 5, 1.99e6, 2e6, 1000.0), (1, 10, 2e4, 2e6, 3000.0), (11, 1, 1e4, 2e6, 3500.0)]),
    "nothing worth flying for: park": observation(
        [(8, 8, 5e4, 2e6, 3000.0), (2, 2, 3e4, 2e6, 3200.0)]),
    "a far relay overflowing soon and a near one half full": observation(
        [(11, 11, 1.95e6, 2e6, 0.0), (6, 6, 1e6, 2e6, 0.0), (0, 11, 2e5, 2e6, 2000.0)], time=7000.0),
    "in the air after a collection, two relays ahead": observation(
        [(9, 9, 0.0, 2e6, 3590.0), (10, 3, 1.5e6, 2e6, 100.0), (3, 10, 1.7e6, 2e6, 50.0)], position=(9, 8),
        energy=200_000.0, spots=((5, 5), (0, 0))),
    "end of the episode: sweep what is left": observation(
        [(9, 9, 8e5, 2e6, 40_000.0), (1, 9, 6e5, 2e6, 40_000.0), (9, 1, 7e5, 2e6, 41_000.0), (2, 2, 3e5, 2e6, 42_000.0)],
        time=42_600.0, horizon=43_200.0),
    "little battery left: only the near relay fits": observation(
        [(7, 6, 1.2e6, 2e6, 0.0), (11, 11, 2e6, 2e6, 0.0)], position=(6, 6), energy=9_000.0),
    "no hover (UGV-like): waiting costs moves": observation(
        [(8, 8, 4e5, 5e5, 1000.0), (2, 9, 1e5, 5e5, 2000.0)], moves=MOVES[:4], range_cells=0.0),
    "buffers above one slot of link: dwell slots": observation(
        [(6, 5, 6e6, 8e6, 0.0), (2, 8, 3e6, 8e6, 1000.0)], position=(6, 5)),
}


@pytest.mark.parametrize("name", HAND_MADE)
@pytest.mark.parametrize("depth", [1, 2, 3])
def test_plan_equals_brute_force_on_hand_made_worlds(name, depth):
    assert check_against_brute_force(HAND_MADE[name], LookaheadPlanner(depth=depth)) in (None, 1)  # no ties here


# bits are whole numbers in the simulator: no subnormal buffers
relay = st.tuples(st.integers(0, 7), st.integers(0, 7), st.one_of(st.just(0.0), st.floats(1.0, 2.5e6)),
                  st.sampled_from([5e5, 2e6, 4e6]),
                  st.one_of(st.none(), st.floats(0, 3000.0)), st.sampled_from([0.0, 1e6, 2e7]))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(relays=st.lists(relay, min_size=1, max_size=4), pos=st.tuples(st.integers(0, 7), st.integers(0, 7)),
       energy=st.floats(2_000.0, 360_000.0), time=st.floats(3000.0, 5000.0), horizon=st.sampled_from([5200.0, 86_400.0]),
       range_cells=st.sampled_from([0.0, 1.0, 1.5]), hover=st.booleans(), depth=st.integers(1, 3),
       fill=st.sampled_from([1.0, 0.8]), factor=st.sampled_from([1.0, 1.4]))
def test_plan_equals_brute_force_on_random_observations(relays, pos, energy, time, horizon, range_cells, hover, depth,
                                                        fill, factor):
    obs = observation(relays, pos, energy=energy, time=time, horizon=horizon, size=8, spots=((0, 0), (7, 4)),
                      range_cells=range_cells, moves=MOVES if hover else MOVES[:4])
    check_against_brute_force(obs, LookaheadPlanner(depth=depth, waits=(1, 5, 30), fill_limit=fill, tour_factor=factor))


def test_parks_when_nothing_is_worth_the_energy_and_goes_before_a_buffer_overflows():
    planner = LookaheadPlanner()
    idle = planner.decide(HAND_MADE["nothing worth flying for: park"])
    assert (idle.move.value, idle.target_kind, idle.target) == ("hover", "safe_spot", [5, 5])
    go = planner.decide(HAND_MADE["a relay next door about to overflow, the rest nearly empty"])
    assert (go.move.value, go.target_kind, go.target) == ("east", "relay", [7, 5])
    # the same relays, emptier: letting the buffer fill is worth more than flying now
    for buffered in (4e5, 1.9e6):
        later = observation([(7, 5, buffered, 2e6, 1000.0), (1, 10, 2e4, 2e6, 3000.0), (11, 1, 1e4, 2e6, 3500.0)])
        assert planner.decide(later).move.value == "hover"


def test_no_relays_means_parking():
    obs = observation([])
    assert LookaheadPlanner().decide(obs).target_kind == "safe_spot"


# --- whole episodes ---------------------------------------------------------------------------------


@st.composite
def small_worlds(draw):
    m = draw(st.integers(4, 9))
    k = draw(st.integers(1, 5))
    clusters = [{"nodes": draw(st.integers(1, 10)), "radius_m": 60.0,
                 "traffic": {"profile": "constant", "rate": draw(st.floats(0.0, 0.3))},
                 "active_from_s": 0.0 if i == 0 else draw(st.sampled_from([0.0, 300.0]))} for i in range(k)]
    return deep_update(TINY, {
        "seed": draw(st.integers(0, 10_000)),
        "horizon_s": draw(st.sampled_from([900.0, 2400.0])),
        "grid": {"size": m, "cell_m": 100.0},
        "clusters": clusters,
        "relays": {"buffer_bits": draw(st.sampled_from([5_000, 50_000, 400_000]))},
        "link": {"rate_bps": draw(st.sampled_from([2_000.0, 50_000.0])), "range_cells": draw(st.sampled_from([0.0, 1.0, 1.5]))},
        "mobile": {
            "battery_j": draw(st.sampled_from([6_000.0, 12_000.0, 25_000.0])),
            "start": [0, 0], "recharge_power_w": draw(st.sampled_from([200.0, 2000.0])),
            "platform": draw(st.sampled_from([{"type": "uav"}, {"type": "ugv", "speed_mps": 5.0}])),
        },
        "safe_spots": draw(st.sampled_from([[[0, 0]], [[0, 0], [m - 1, m - 1]]])),
        "moves": draw(st.sampled_from([MOVES, MOVES[:4]])),
    })


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=small_worlds(), depth=st.integers(1, 3))
def test_never_depletes_with_small_batteries(data, depth):
    sim, m = run_episode(parse_scenario(data), LookaheadPlanner(depth=depth))
    assert not m["depleted"]
    assert sim.energy_j >= 0.0 and min(sim.trace.energy_j) >= 0.0


def test_dwelling_without_hover_keeps_a_way_home():
    """Found by the test above: a UGV without hover dwelling on a range-0 relay steps off it every
    other slot, which greedy's dwell guard does not count; the one-step check catches it."""
    data = deep_update(TINY, {
        "seed": 0, "horizon_s": 2400.0, "grid": {"size": 4, "cell_m": 100.0},
        "clusters": [{"nodes": 1, "radius_m": 60.0, "traffic": {"profile": "constant", "rate": 0.0}},
                     {"nodes": 2, "radius_m": 60.0, "traffic": {"profile": "constant", "rate": 0.25}, "active_from_s": 300.0}],
        "relays": {"buffer_bits": 50_000}, "link": {"rate_bps": 2000.0, "range_cells": 0.0},
        "mobile": {"battery_j": 12_000.0, "start": [0, 0], "recharge_power_w": 200.0,
                   "platform": {"type": "ugv", "speed_mps": 5.0}},
        "safe_spots": [[0, 0]], "moves": MOVES[:4],
    })
    sim, m = run_episode(parse_scenario(data), LookaheadPlanner(depth=1))
    assert not m["depleted"] and min(sim.trace.energy_j) >= 0.0
    assert m["data_collected_bits"] > 0


def test_same_seed_gives_identical_metrics_bytes(tmp_path):
    scenario = random_world(np.random.default_rng(11), horizon_s=14_400.0)
    for out in ("a", "b"):
        sim, m = run_episode(scenario, make_planner("lookahead"))
        write_episode(sim, m, tmp_path / out, plots=False)
    first = (tmp_path / "a" / "metrics.json").read_bytes()
    assert first == (tmp_path / "b" / "metrics.json").read_bytes()
    assert b'"data_collected_bits"' in first


def test_served_by_name_and_stateless():
    planner = make_planner("lookahead")
    assert isinstance(planner, LookaheadPlanner) and planner.name == "lookahead" and not planner.learned
    observations = list(HAND_MADE.values())
    first = [planner.decide(o) for o in observations]
    again = [make_planner("lookahead").decide(o) for o in reversed(observations)][::-1]  # fresh, other order
    planner.reset(seed=5)
    assert first == again == planner.decide_batch(observations)
    # the service sends a validated copy of the same observation: same answer
    copies = [Observation.model_validate_json(o.model_dump_json()) for o in observations]
    assert [planner.decide(o) for o in copies] == first
    # the service's pool loads it as a stateless (not episodic) planner that answers the same
    from service.planner_pool import PlannerPool

    entry = PlannerPool(only=["lookahead"]).load().entry("lookahead")
    assert not entry.episodic and not entry.learned and entry.description == LookaheadPlanner.description
    assert entry.planner.decide_batch(copies) == first
