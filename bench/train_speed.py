"""Training speed: our DQN trainer against Stable-Baselines3's DQN, same env, net, batch, ratio.

Both learn on the four-move Gymnasium env (``collector_sim/CollectorSim-v0``, random worlds,
1-hour windows, hover enabled so SB3's unmasked actions are all legal) with a 2x256 MLP, batch
128, replay 100k, one gradient update per ``--ratio`` env steps, the target network copied every
1000 gradient updates, 1 torch thread, 4 envs stepped together (SB3: DummyVecEnv of 4). Wall time
covers everything both do per step: acting, env, storing, updating.

Ours runs twice, with double-DQN targets (our default; one more forward pass per update than
plain DQN) and with plain DQN targets (what SB3's DQN computes). The three trainers take turns of
``--segment`` env steps each (double, SB3, plain, double, ...) until each has made ``--steps``, and
each one's time is the sum of its turns: a slow spell of a shared machine (other jobs, a noisy
neighbour of the VM) then falls on all three alike instead of on whichever ran through it. At
each turn's end ours skips what a run does at its last step (a greedy evaluation, a checkpoint:
SB3 does neither), and SB3's epsilon is read from the progress of the whole run, not of the
turn's ``learn()`` call. ``ms_per_update`` is our update alone (gathering the minibatch from the
memory included), timed one by one (``--timed-updates``) over fresh minibatches after the runs;
the median is reported (robust to the other jobs of a shared machine preempting us), the mean
next to it.

Both see the same worlds: the n-th env reset first gets the n-th world sequence (a new random world
every 3 episodes, as in training), so neither draws cheaper worlds to build or simulate by chance.

The last line printed is a JSON object: ours_sps, sb3_sps, ratio, ms_per_update (double DQN), the
same for plain DQN (``*_plain``) and the mean update times, each the best of the ``--repeat``
repeats of the whole comparison; the ratio of each repeat (ours over SB3 in it),
``ratios_per_repeat`` (``ratios_plain_per_repeat``), their median, ``ratio_median_of_repeats``
(``ratio_plain_median_of_repeats``), and their geometric mean, ``ratio_geomean_of_repeats``, with
its 95% confidence interval, ``ratio_ci95`` (a t interval on the logarithms: other jobs slow a run
by a factor).

Before the timed repeats the three trainers run ``--warmup`` env steps each, untimed (default:
``--steps``, one whole repeat on the same worlds). What a process pays once - torch's first calls,
the per-process layout tables of the encoder, made by whichever trainer first meets a world -
would otherwise fall on the first repeat's first trainer in every turn, our double DQN (measured:
2.94 s of CPU for its first 3000 steps in a fresh process, 2.14 and 2.20 s for the same steps run
again).

``--clock cpu`` times with the process's CPU time instead of the wall clock (both trainers run
single-threaded in this process): on a machine shared with other jobs the wall-clock ratio moves
with their load between the three runs, the CPU-time ratio much less.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from simulator.app.compare.stats import geometric_mean_interval

clock = time.perf_counter  # --clock cpu: time.process_time


class SameWorlds:
    """Make every env draw its worlds from a fixed sequence keyed by the order envs are first reset."""

    def __init__(self):
        from planners.dqn.env import CollectorSimEnv

        self.cls, self.original = CollectorSimEnv, CollectorSimEnv._pick_world
        self.envs = 0
        self.keys: dict[int, list[int]] = {}  # env index -> the world key of each of its resets

    def __enter__(self):
        bench = self

        def pick(env, options):  # the env's own named-world path, with the bench's key
            if not hasattr(env, "_bench_index"):
                env._bench_index, env._bench_resets = bench.envs, 0
                bench.envs += 1
            key = 10_000 * env._bench_index + env._bench_resets // env.world_episodes
            env._bench_resets += 1
            bench.keys.setdefault(env._bench_index, []).append(key)
            return bench.original(env, {"world": key})

        self.cls._pick_world = pick
        return self

    def __exit__(self, *exc):
        self.cls._pick_world = self.original


class Ours:
    """Our trainer, advanced ``advance(n)`` env steps at a time (timed by ``clock``)."""

    def __init__(self, steps: int, ratio: int, starts: int, double: bool):
        from planners.dqn.agent import DQNConfig
        from planners.dqn.train import RunSpec, Trainer

        spec = RunSpec(kind="moves", random_worlds=True, window_s=3600.0, reward="paper", steps=0, seed=0,
                       eval_every=10**12, checkpoint_every=10**12)
        # Pinned, not the training defaults: the settings this bench has always compared (SB3 has no
        # n-step returns; lr and the epsilon schedule as in the earlier measurements).
        cfg = DQNConfig(hidden=(256, 256), batch=128, memory=100_000, train_every=ratio, learning_starts=starts,
                        target_every=1000, envs=4, threads=1, double=double, n_step=1, lr=5e-4, eps_decay=0.97)
        self.tmp = tempfile.TemporaryDirectory()
        t = self.trainer = Trainer(spec, cfg, Path(self.tmp.name), ["bench"])
        # Not part of the timing, and SB3 does none of it: the model file, the log, and what a
        # run does at its last step (a greedy evaluation, a checkpoint), which ends every segment here.
        t.export_model = lambda stem: None
        t._write_log = lambda plot=True: None
        t._log = lambda eps, evaluate: None
        t.save_checkpoint = lambda: None
        self.worlds, self.seconds = SameWorlds(), 0.0

    def advance(self, steps: int) -> None:
        t = self.trainer
        t.spec = dataclasses.replace(t.spec, steps=t.step + steps)
        with self.worlds:
            t0 = clock()
            t.run()
            self.seconds += clock() - t0

    def update_ms(self, n: int) -> tuple[float, float]:
        """Median and mean ms of one update (of ``n`` timed) on the filled memory, the minibatch
        gather included."""
        agent, m = self.trainer.agent, self.trainer.memory
        for _ in range(20):  # warm-up
            agent.update_from(m, m.sample_indices(128))
        times = []
        for _ in range(n):
            i = m.sample_indices(128)
            t1 = clock()
            agent.update_from(m, i)  # as in training: gathering the minibatch is included
            times.append(clock() - t1)
        self.tmp.cleanup()
        return float(np.median(times)) * 1000, float(np.mean(times)) * 1000


class SB3:
    """Stable-Baselines3's DQN on the same env, advanced ``advance(n)`` env steps at a time."""

    def __init__(self, steps: int, ratio: int, starts: int):
        from stable_baselines3 import DQN
        from stable_baselines3.common.env_util import make_vec_env

        from planners.dqn.env import CollectorSimEnv

        venv = make_vec_env(lambda: CollectorSimEnv(window_s=3600.0, reward="paper"), n_envs=4, seed=0)
        self.model = DQN("MlpPolicy", venv, policy_kwargs={"net_arch": [256, 256]}, batch_size=128,
                         buffer_size=100_000, learning_starts=starts, train_freq=max(1, ratio // 4), gradient_steps=1,
                         target_update_interval=1000 * ratio,  # env steps: every 1000 gradient updates, as ours
                         device="cpu", seed=0, verbose=0)
        # SB3's epsilon follows the progress of the current learn() call, and each segment is one:
        # read it from the progress of the whole run instead, as one call of ``steps`` would.
        full, model = self.model.exploration_schedule, self.model
        self.model.exploration_schedule = lambda _progress: full(1.0 - model.num_timesteps / steps)
        self.worlds, self.seconds = SameWorlds(), 0.0

    def advance(self, steps: int) -> None:
        with self.worlds:
            t0 = clock()
            self.model.learn(total_timesteps=steps, reset_num_timesteps=self.model.num_timesteps == 0)
            self.seconds += clock() - t0
        assert torch.get_num_threads() == 1, torch.get_num_threads()


def one_repeat(steps: int, ratio: int, starts: int, segment: int, timed_updates: int) -> dict[str, float]:
    """Env steps per second of our double DQN, SB3's DQN and our plain DQN, run in turns of
    ``segment`` env steps each, so that a slow spell of a shared machine falls on all three."""
    runs = {"double": Ours(steps, ratio, starts, True), "sb3": SB3(steps, ratio, starts),
            "plain": Ours(steps, ratio, starts, False)}
    for done in range(0, steps, segment):
        for run in runs.values():
            torch.set_num_threads(1)
            run.advance(min(segment, steps - done))
    out = {name: steps / run.seconds for name, run in runs.items()}
    for name in ("double", "plain"):
        out[f"{name}_ms"], out[f"{name}_ms_mean"] = runs[name].update_ms(timed_updates)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=12_000)
    ap.add_argument("--ratio", type=int, default=4, help="env steps per gradient update (a multiple of 4)")
    ap.add_argument("--learning-starts", type=int, default=1000)
    ap.add_argument("--segment", type=int, default=1000,
                    help="env steps each trainer runs in its turn (a multiple of 4; --steps: one turn each)")
    ap.add_argument("--timed-updates", type=int, default=500, help="single updates timed for ms_per_update")
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall", help="time by the wall clock or by CPU time")
    ap.add_argument("--repeat", type=int, default=3, help="repeats of the whole comparison")
    ap.add_argument("--warmup", type=int, default=None,
                    help="env steps each trainer runs once, untimed, before the repeats (a multiple of 4; 0: none; "
                         "default: --steps)")
    a = ap.parse_args()
    if min(a.steps, a.segment, a.ratio) <= 0 or a.steps % 4 or a.segment % 4 or a.ratio % 4:
        ap.error("--steps, --segment and --ratio must be positive multiples of 4 (the 4 envs step together)")
    if a.warmup is None:
        a.warmup = a.steps
    if a.warmup < 0 or a.warmup % 4:
        ap.error("--warmup must be a multiple of 4, 0 or more")
    if a.timed_updates < 1:
        ap.error("--timed-updates must be at least 1")
    global clock
    clock = time.process_time if a.clock == "cpu" else time.perf_counter
    torch.set_num_threads(1)
    if a.warmup:  # untimed: the first calls and per-process tables, paid once for all three
        one_repeat(a.warmup, a.ratio, min(a.learning_starts, a.warmup // 2), min(a.segment, a.warmup), 1)
    reps = []
    for rep in range(a.repeat):
        r = one_repeat(a.steps, a.ratio, a.learning_starts, a.segment, a.timed_updates)
        reps.append(r)
        print(f"[{rep + 1}/{a.repeat}] env steps/s: ours double DQN {r['double']:.0f}, SB3 {r['sb3']:.0f}, ours plain DQN "
              f"{r['plain']:.0f}; ratios {r['double'] / r['sb3']:.3f}, {r['plain'] / r['sb3']:.3f}; ms per update "
              f"{r['double_ms']:.3f}, {r['plain_ms']:.3f} (median)", flush=True)
    paired = [round(r["double"] / r["sb3"], 3) for r in reps]
    paired_plain = [round(r["plain"] / r["sb3"], 3) for r in reps]
    geomean, low, high = geometric_mean_interval(paired)
    low, high = (None, None) if low is None else (round(low, 3), round(high, 3))
    best = {k: max(r[k] for r in reps) for k in ("double", "sb3", "plain")}
    fastest = {k: min(r[k] for r in reps) for k in ("double_ms", "plain_ms", "double_ms_mean", "plain_ms_mean")}
    print(json.dumps({"ours_sps": round(best["double"], 1), "sb3_sps": round(best["sb3"], 1),
                      "ratio": round(best["double"] / best["sb3"], 3),
                      "ratios_per_repeat": paired, "ratios_plain_per_repeat": paired_plain,
                      "ratio_median_of_repeats": float(np.median(paired)),
                      "ratio_plain_median_of_repeats": float(np.median(paired_plain)),
                      "ratio_geomean_of_repeats": round(geomean, 3),
                      "ratio_ci95": [low, high], "segment": a.segment, "warmup": a.warmup,
                      "ms_per_update": round(fastest["double_ms"], 3), "ours_plain_sps": round(best["plain"], 1),
                      "ratio_plain": round(best["plain"] / best["sb3"], 3), "ms_per_update_plain": round(fastest["plain_ms"], 3),
                      "ms_per_update_mean": round(fastest["double_ms_mean"], 3),
                      "ms_per_update_plain_mean": round(fastest["plain_ms_mean"], 3)}))


if __name__ == "__main__":
    main()
