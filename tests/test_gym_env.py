"""The Gymnasium envs: API conformance, the same SimPy model underneath, windows, and the mask."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from planners.dqn.encoding import encode_moves, encode_targets, move_mask
from planners.greedy import GreedyPlanner
from simulator.episode import run_episode
from planners.dqn.env import ENV_ID, TARGET_ENV_ID, CollectorSimEnv, register_envs
from simulator.metrics import episode_metrics
from simulator.moves import MOVE_ORDER
from simulator.scenario import load_scenario

DIURNAL = "scenarios/diurnal.yaml"


@pytest.mark.parametrize("env_id", [ENV_ID, TARGET_ENV_ID])
def test_check_env_passes(env_id):
    register_envs()
    env = gym.make(env_id, window_s=1800.0)
    check_env(env.unwrapped, skip_render_check=True)


def test_observations_of_many_full_relays_are_in_the_observation_space():
    """The total fill grows with the relay count: seed 63's training world (58 relays, buffers
    filling) reads 5.007 in it, outside the [-5, 5] box declared before."""
    env = CollectorSimEnv(window_s=1800.0)
    obs, _ = env.reset(seed=63)
    assert env.observation_space.contains(obs)
    assert float(abs(obs).max()) > 5.0  # the world that broke the old box


def test_env_runs_the_simulator_itself():
    """Driving the env with greedy's moves gives exactly greedy's in-process episode."""
    s = load_scenario("scenarios/static.yaml").with_seed(4)
    s = s.model_copy(update={"horizon_s": 7200.0})
    _, expected = run_episode(s, GreedyPlanner(), record=False)
    env = CollectorSimEnv(s)
    env.reset(seed=0, options={"world_seed": 4})
    planner = GreedyPlanner()
    total = 0.0
    while True:
        mv = planner.act(env.obs)
        _, r, term, trunc, _ = env.step(MOVE_ORDER.index(mv))
        total += r
        if term or trunc:
            break
    got = episode_metrics(env.sim)
    assert term and not trunc  # the whole horizon: a real end, not a time limit
    for key in ("data_collected_bits", "energy_used_j", "slots", "data_dropped_bits"):
        assert got[key] == expected[key]
    assert total == pytest.approx(expected["total_reward"], abs=1e-6)


def test_windows_start_at_random_times_and_end_truncated():
    env = CollectorSimEnv(DIURNAL, window_s=600.0, end_window_p=0.0)
    starts = set()
    for seed in range(5):
        env.reset(seed=seed)
        starts.add(env.sim.start_s)
        n = 0
        while True:
            _, _, term, trunc, _ = env.step(MOVE_ORDER.index(move_safe(env)))
            n += 1
            if term or trunc:
                break
        assert trunc and not term
        assert n == 60  # 600 s of 10 s slots
    assert len(starts) == 5 and all(s % 10 == 0 for s in starts)


@pytest.mark.parametrize("env_cls", ["moves", "targets"])
def test_a_window_at_the_end_runs_to_the_horizon_and_pays_for_what_is_left(env_cls):
    """Random worlds whose slot does not divide the time from the window's start to the horizon:
    an end window still ends at the horizon itself, terminated, its last reward net of the bits
    left in the buffers (its other terms, energy and drops, only lower it)."""
    from planners.dqn.target_env import TargetEnv

    cls = CollectorSimEnv if env_cls == "moves" else TargetEnv
    env = cls(window_s=3600.0, end_window_p=1.0, reward="efficiency")
    odd = 0
    for seed in range(6):
        env.reset(seed=seed)
        s = env.sim.scenario
        odd += (s.horizon_s - 3600.0) % s.slot_s > 1e-6
        while True:
            before = int(env.sim.bank.collected_bits.sum())
            _, reward, term, trunc, _ = env.step(int(np.flatnonzero(env.mask)[0]))
            if term or trunc:
                break
        assert term and not trunc and not env.sim.depleted and env.sim.stop_s == s.horizon_s
        got = (int(env.sim.bank.collected_bits.sum()) - before) / env._cap_ref  # this last step's data
        left = env.sim.bank.buffered_total_bits / env._cap_ref
        assert left > 0 and reward <= got - left + 1e-9
    assert odd > 0  # some worlds' windows would have stopped short of the horizon


def move_safe(env):
    mask = env.mask
    return MOVE_ORDER[int(np.flatnonzero(mask)[0])]


def test_a_seeded_reset_depends_on_its_seed_only_and_a_short_window_holds_a_slot():
    def first_obs(env, **options):
        return env.reset(seed=5, options=options or None)[0]

    fresh = first_obs(CollectorSimEnv(window_s=3600.0))
    used = CollectorSimEnv(window_s=3600.0)
    used.reset(options={"world": 3})  # a named world cached: the next seeded reset used to replay it
    assert np.array_equal(first_obs(used), fresh)
    env = CollectorSimEnv(window_s=1.0, hover=False)  # shorter than any generated world's slot
    for seed in range(20):
        env.reset(seed=seed)  # raised "holds no decision slot" where a slot outlasted the window
        assert env.sim.stop_s - env.sim.start_s >= env.sim.scenario.slot_s * (1 - 1e-9) and env.obs is not None


def test_same_seed_same_episode():
    runs = []
    for _ in range(2):
        env = CollectorSimEnv(window_s=1800.0)
        obs, info = env.reset(seed=11)
        seq = [obs]
        rng = np.random.default_rng(0)
        for _ in range(50):
            obs, r, term, trunc, info = env.step(int(rng.choice(np.flatnonzero(info["action_mask"]))))
            seq.append(obs)
            if term or trunc:
                break
        runs.append(np.stack(seq))
    assert np.array_equal(runs[0], runs[1])


def test_disallowed_hover_is_a_clear_error():
    env = CollectorSimEnv("scenarios/paper.yaml")
    _, info = env.reset(seed=0)
    assert info["action_mask"][MOVE_ORDER.index(MOVE_ORDER[4])] == 0  # hover is masked
    with pytest.raises(ValueError, match="hover"):
        env.step(4)


def test_mask_refuses_off_grid_moves():
    env = CollectorSimEnv("scenarios/paper.yaml")  # starts in the south-west corner
    _, info = env.reset(seed=0)
    mask = info["action_mask"].astype(bool)
    names = [m.value for m, ok in zip(MOVE_ORDER, mask) if ok]
    assert names == ["north", "east"]


@pytest.mark.parametrize("env_cls", ["moves", "targets"])
def test_masked_random_policy_never_depletes(env_cls):
    """Random masked actions on random worlds with tiny batteries: the battery never runs out."""
    from planners.dqn.target_env import TargetEnv
    from planners.dqn.worlds import random_world

    cls = CollectorSimEnv if env_cls == "moves" else TargetEnv
    rng = np.random.default_rng(5)
    near_empty = 0
    for episode in range(8):
        world = random_world(np.random.default_rng(200 + episode), horizon_s=5400.0, hover=episode % 3 != 0)
        # About 25 slots of flight per charge: the mask has to be right at the edge, often.
        battery = 25 * 126.0 * world.slot_s
        world = world.model_copy(update={"mobile": world.mobile.model_copy(update={"battery_j": battery})})
        env = cls(world, reward="efficiency")
        _, info = env.reset(seed=episode)
        while True:
            a = int(rng.choice(np.flatnonzero(info["action_mask"])))
            _, _, term, trunc, info = env.step(a)
            assert not env.sim.depleted
            near_empty += env.sim.energy_j < 0.4 * battery
            if term or trunc:
                break
    assert near_empty > 5  # the runs did fly the battery down


def test_no_masked_move_is_taken_by_the_shipped_planners_over_an_episode():
    from planners.dqn.planner import DQNPlanner, DQNTargetPlanner

    s = load_scenario("scenarios/burst.yaml").model_copy(update={"horizon_s": 3 * 3600.0})
    for planner in (DQNPlanner(), DQNTargetPlanner()):
        checked = []

        class Checked:
            def reset(self, seed=None):
                planner.reset(seed)

            def act(self, obs):
                mv = planner.act(obs)
                checked.append(bool(move_mask(obs)[MOVE_ORDER.index(mv)]))
                return mv

        _, m = run_episode(s, Checked(), record=False)
        assert checked and all(checked)
        assert not m["depleted"]


def test_encodings_do_not_depend_on_k_or_grid_size():
    dims = set()
    for name in ("paper", "diurnal", "large"):
        env = CollectorSimEnv(f"scenarios/{name}.yaml")
        env.reset(seed=0)
        f1, _ = encode_moves(env.obs)
        f2, m2, _ = encode_targets(env.obs)
        dims.add((f1.shape, f2.shape, m2.shape))
        assert np.isfinite(f1).all() and np.isfinite(f2).all()
        assert np.abs(f1).max() <= 5 and np.abs(f2).max() <= 5
    assert len(dims) == 1


@pytest.mark.parametrize("targets", [False, True])
def test_recharging_counts_as_elapsed_time_in_the_smdp_discount(tiny, targets):
    """A step that ends in a recharge reports the recharge's simulated time: elapsed_slots = slots
    flown + recharge time / slot length, so gamma ** elapsed_slots makes recharging cost time."""
    from planners.dqn.target_env import TargetEnv

    s = tiny(horizon_s=7200.0, mobile={"battery_j": 50_000.0, "recharge_power_w": 20.0})  # recharges take many slots
    env = (TargetEnv if targets else CollectorSimEnv)(s)
    env.reset(seed=0)
    if targets:
        _, _, _, _, out = env.step(1)  # go collect the first candidate relay: no recharge on the way
        assert out["elapsed_slots"] == pytest.approx(out["slots"]) and out["slots"] >= 1
        used = env.sim.energy_used_j
        _, _, _, _, back = env.step(0)  # park: back to the pad, which recharges to full
    else:
        _, _, _, _, out = env.step(1)  # east, off the pad
        assert out["elapsed_slots"] == pytest.approx(1.0)
        used = env.sim.energy_used_j
        _, _, _, _, back = env.step(3)  # west, back onto the pad at (0, 0): the slot ends in a recharge
    if targets:  # the park macro may go on parking after the recharge: its slots plus the recharge
        assert back["elapsed_slots"] > back["slots"] + 20
        return
    recharge_slots = env.sim.energy_used_j / s.mobile.recharge_power_w / s.slot_s  # refilled from empty-of-use
    assert env.sim.energy_used_j > used and recharge_slots > 10
    assert back["elapsed_slots"] == pytest.approx(1 + recharge_slots, rel=1e-6)
