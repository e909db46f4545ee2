"""Training speed: our DQN trainer against Stable-Baselines3's DQN, same env, net, batch, ratio.

Both learn on the four-move Gymnasium env (``collector_sim/CollectorSim-v0``, random worlds,
1-hour windows, hover enabled so SB3's unmasked actions are all legal) with a 2x256 MLP, batch
128, replay 100k, one gradient update per ``--ratio`` env steps, the target network copied every
1000 gradient updates, 1 torch thread, 4 envs stepped together (SB3: DummyVecEnv of 4). Wall time
covers everything both do per step: acting, env, storing, updating.

Ours runs twice, with double-DQN targets (our default; one more forward pass per update than
plain DQN) and with plain DQN targets (what SB3's DQN computes); SB3 runs in between.
``ms_per_update`` is our update alone (gathering the minibatch from the memory included), timed
one by one over fresh minibatches after the run; the median is reported (robust to the other
jobs of a shared machine preempting us), the mean next to it.

Both see the same worlds: the n-th env reset first gets the n-th world sequence (a new random world
every 3 episodes, as in training), so neither draws cheaper worlds to build or simulate by chance.

The last line printed is a JSON object: ours_sps, sb3_sps, ratio, ms_per_update (double DQN), the
same for plain DQN (``*_plain``) and the mean update times, each the best of the repeats; and the
ratio of each repeat (ours in it over SB3 in it), ``ratios_per_repeat`` (``ratios_plain_per_repeat``),
and their median, ``ratio_median_of_repeats`` (``ratio_plain_median_of_repeats``); the geometric
mean of the paired ratios, ``ratio_geomean_of_repeats``, with its 95% confidence interval,
``ratio_ci95`` (a t interval on the logarithms: other jobs slow a run by a factor).

Each trainer runs ``--repeat`` times (interleaved: double, SB3, plain, double, ...) and the best
run of each counts, as ``timeit`` takes the best: on a shared machine other jobs only ever slow a
run down, and one run each moved the ratio by 0.3 between two invocations (measured).

``--clock cpu`` times with the process's CPU time instead of the wall clock (both trainers run
single-threaded in this process): on a machine shared with other jobs the wall-clock ratio moves
with their load between the three runs, the CPU-time ratio much less.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from scipy import stats

clock = time.perf_counter  # --clock cpu: time.process_time


class SameWorlds:
    """Make every env draw its worlds from a fixed sequence keyed by the order envs are first reset."""

    def __init__(self):
        from planners.dqn.env import CollectorSimEnv

        self.cls, self.original = CollectorSimEnv, CollectorSimEnv._pick_world
        self.envs = 0

    def __enter__(self):
        bench = self

        def pick(env, options):  # the env's own named-world path, with the bench's key
            if not hasattr(env, "_bench_index"):
                env._bench_index, env._bench_resets = bench.envs, 0
                bench.envs += 1
            key = 10_000 * env._bench_index + env._bench_resets // env.world_episodes
            env._bench_resets += 1
            return bench.original(env, {"world": key})

        self.cls._pick_world = pick
        return self

    def __exit__(self, *exc):
        self.cls._pick_world = self.original


def ours(steps: int, ratio: int, starts: int, double: bool = True) -> tuple[float, float, float]:
    from planners.dqn.agent import DQNConfig
    from planners.dqn.train import RunSpec, Trainer

    spec = RunSpec(kind="moves", random_worlds=True, window_s=3600.0, reward="paper", steps=steps, seed=0,
                   eval_every=10**12, checkpoint_every=10**12)
    # Pinned, not the training defaults: the settings this bench has always compared (SB3 has no
    # n-step returns; lr and the epsilon schedule as in the earlier measurements).
    cfg = DQNConfig(hidden=(256, 256), batch=128, memory=100_000, train_every=ratio, learning_starts=starts,
                    target_every=1000, envs=4, threads=1, double=double, n_step=1, lr=5e-4, eps_decay=0.97)
    with tempfile.TemporaryDirectory() as tmp:
        t = Trainer(spec, cfg, Path(tmp), ["bench"])
        t.export_model = lambda stem: None  # not part of the timing
        t._write_log = lambda plot=True: None
        t0 = clock()
        with SameWorlds():
            t.run()
        sps = steps / (clock() - t0)
        m = t.memory
        for _ in range(20):  # warm-up
            t.agent.update_from(m, m.sample_indices(128))
        times = []
        for _ in range(500):
            i = m.sample_indices(128)
            t1 = clock()
            t.agent.update_from(m, i)  # as in training: gathering the minibatch is included
            times.append(clock() - t1)
    return sps, float(np.median(times)) * 1000, float(np.mean(times)) * 1000


def sb3(steps: int, ratio: int, starts: int) -> float:
    from stable_baselines3 import DQN
    from stable_baselines3.common.env_util import make_vec_env

    from planners.dqn.env import CollectorSimEnv

    venv = make_vec_env(lambda: CollectorSimEnv(window_s=3600.0, reward="paper"), n_envs=4, seed=0)
    model = DQN("MlpPolicy", venv, policy_kwargs={"net_arch": [256, 256]}, batch_size=128, buffer_size=100_000,
                learning_starts=starts, train_freq=max(1, ratio // 4), gradient_steps=1,
                target_update_interval=1000 * ratio,  # env steps: every 1000 gradient updates, as ours
                device="cpu", seed=0, verbose=0)
    t0 = clock()
    with SameWorlds():
        model.learn(total_timesteps=steps)
    sps = steps / (clock() - t0)
    assert torch.get_num_threads() == 1, torch.get_num_threads()
    return sps


def ratio_interval(paired: list[float]) -> tuple[float | None, float | None]:
    """95% confidence interval of the geometric mean of the paired ratios (Student's t on their
    logarithms: a run is slowed by a factor, so the noise is multiplicative); None below 2 repeats."""
    if len(paired) < 2:
        return None, None
    logs = np.log(paired)
    half = stats.t.ppf(0.975, len(logs) - 1) * logs.std(ddof=1) / np.sqrt(len(logs))
    return round(float(np.exp(logs.mean() - half)), 3), round(float(np.exp(logs.mean() + half)), 3)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=12_000)
    ap.add_argument("--ratio", type=int, default=4, help="env steps per gradient update (a multiple of 4)")
    ap.add_argument("--learning-starts", type=int, default=1000)
    ap.add_argument("--no-double", action="store_true", help="ignored: double and plain DQN are both always run")
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall", help="time by the wall clock or by CPU time")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each trainer, interleaved; the best of each counts")
    a = ap.parse_args()
    global clock
    clock = time.process_time if a.clock == "cpu" else time.perf_counter
    torch.set_num_threads(1)
    runs: dict[str, list] = {"double": [], "sb3": [], "plain": []}
    for rep in range(a.repeat):
        for name, double in (("double", True), ("sb3", None), ("plain", False)):
            if double is None:
                torch.set_num_threads(1)
                runs["sb3"].append(sb3(a.steps, a.ratio, a.learning_starts))
                print(f"[{rep + 1}/{a.repeat}] sb3 (plain DQN): {runs['sb3'][-1]:.0f} env steps/s, "
                      f"{torch.get_num_threads()} thread", flush=True)
                continue
            runs[name].append(ours(a.steps, a.ratio, a.learning_starts, double=double))
            sps, med, mean = runs[name][-1]
            print(f"[{rep + 1}/{a.repeat}] ours ({name} DQN): {sps:.0f} env steps/s, {med:.3f} ms per update "
                  f"(median; mean {mean:.3f}), {torch.get_num_threads()} thread", flush=True)
    # Best of the repeats for each trainer: other jobs only ever slow a run down.
    s_sps = max(runs["sb3"])
    (d_sps, d_med, d_mean), (p_sps, p_med, p_mean) = (
        (max(r[0] for r in runs[k]), min(r[1] for r in runs[k]), min(r[2] for r in runs[k])) for k in ("double", "plain"))
    paired = [round(d[0] / s, 3) for d, s in zip(runs["double"], runs["sb3"])]
    paired_plain = [round(p[0] / s, 3) for p, s in zip(runs["plain"], runs["sb3"])]
    low, high = ratio_interval(paired)
    print(json.dumps({"ours_sps": round(d_sps, 1), "sb3_sps": round(s_sps, 1), "ratio": round(d_sps / s_sps, 3),
                      "ratios_per_repeat": paired, "ratios_plain_per_repeat": paired_plain,
                      "ratio_median_of_repeats": float(np.median(paired)),
                      "ratio_plain_median_of_repeats": float(np.median(paired_plain)),
                      "ratio_geomean_of_repeats": round(float(np.exp(np.mean(np.log(paired)))), 3),
                      "ratio_ci95": [low, high],
                      "ms_per_update": round(d_med, 3), "ours_plain_sps": round(p_sps, 1),
                      "ratio_plain": round(p_sps / s_sps, 3), "ms_per_update_plain": round(p_med, 3),
                      "ms_per_update_mean": round(d_mean, 3), "ms_per_update_plain_mean": round(p_mean, 3)}))


if __name__ == "__main__":
    main()
