"""Training speed: our DQN trainer against Stable-Baselines3's DQN, same env, net, batch, ratio.

Both learn on the four-move Gymnasium env (``collector_sim/CollectorSim-v0``, random worlds,
1-hour windows, hover enabled so SB3's unmasked actions are all legal) with a 2x256 MLP, batch
128, replay 100k, one gradient update per ``--ratio`` env steps, 1 torch thread, 4 envs stepped
together (SB3: DummyVecEnv of 4). Wall time covers everything both do per step: acting, env,
storing, updating. ``ms_per_update`` is our update alone, timed over fresh minibatches.

The last line printed is a JSON object: ours_sps, sb3_sps, ratio, ms_per_update.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


def ours(steps: int, ratio: int, starts: int, double: bool = True) -> tuple[float, float]:
    from planners.dqn.agent import DQNConfig
    from planners.dqn.train import RunSpec, Trainer

    spec = RunSpec(kind="moves", random_worlds=True, window_s=3600.0, reward="paper", steps=steps, seed=0,
                   eval_every=10**12, checkpoint_every=10**12)
    cfg = DQNConfig(hidden=(256, 256), batch=128, memory=100_000, train_every=ratio, learning_starts=starts,
                    target_every=1000, envs=4, threads=1, double=double)
    with tempfile.TemporaryDirectory() as tmp:
        t = Trainer(spec, cfg, Path(tmp), ["bench"])
        t.export_model = lambda stem: None  # not part of the timing
        t._write_log = lambda plot=True: None
        t0 = time.perf_counter()
        t.run()
        sps = steps / (time.perf_counter() - t0)
        m = t.memory
        for _ in range(20):  # warm-up
            i = m.sample_indices(128)
            t.agent.update(m.obs[i], m.action[i], m.ret[i], m.discount[i], m.next_obs[i], m.next_mask[i])
        n, spent = 300, 0.0
        for _ in range(n):
            i = m.sample_indices(128)
            batch = (m.obs[i], m.action[i], m.ret[i], m.discount[i], m.next_obs[i], m.next_mask[i])
            t1 = time.perf_counter()
            t.agent.update(*batch)
            spent += time.perf_counter() - t1
    return sps, spent / n * 1000


def sb3(steps: int, ratio: int, starts: int) -> float:
    from stable_baselines3 import DQN
    from stable_baselines3.common.env_util import make_vec_env

    from simulator.gym_env import CollectorSimEnv

    venv = make_vec_env(lambda: CollectorSimEnv(window_s=3600.0, reward="paper"), n_envs=4, seed=0)
    model = DQN("MlpPolicy", venv, policy_kwargs={"net_arch": [256, 256]}, batch_size=128, buffer_size=100_000,
                learning_starts=starts, train_freq=max(1, ratio // 4), gradient_steps=1, target_update_interval=1000,
                device="cpu", seed=0, verbose=0)
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    return steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=12_000)
    ap.add_argument("--ratio", type=int, default=4, help="env steps per gradient update (a multiple of 4)")
    ap.add_argument("--learning-starts", type=int, default=1000)
    ap.add_argument("--no-double", action="store_true", help="plain DQN targets, as SB3's DQN (ours defaults to double DQN)")
    a = ap.parse_args()
    torch.set_num_threads(1)
    ours_sps, ms = ours(a.steps, a.ratio, a.learning_starts, double=not a.no_double)
    print(f"ours: {ours_sps:.0f} env steps/s, {ms:.3f} ms per update", flush=True)
    torch.set_num_threads(1)
    sb3_sps = sb3(a.steps, a.ratio, a.learning_starts)
    print(f"sb3:  {sb3_sps:.0f} env steps/s", flush=True)
    print(json.dumps({"ours_sps": round(ours_sps, 1), "sb3_sps": round(sb3_sps, 1),
                      "ratio": round(ours_sps / sb3_sps, 3), "ms_per_update": round(ms, 3)}))


if __name__ == "__main__":
    main()
