"""Train the ``dqn-map`` model: ``python -m planners.dqn.map_train --out runs/map``.

The shared trainer (``planners.dqn.train.Trainer``: CER, the target network, double DQN, n-step
returns, the epsilon schedule with eps_expt, the SMDP discount) on generated random worlds (UAV
and UGV, hover drawn per world, K 2-60, grids 8-60), with the efficiency reward, selecting the
``best`` model on the generated validation family (never on the shipped scenario files). The
defaults are the shipped model's run (docs/dqn_map.md); every number is fixed by ``--seed``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from planners.dqn.config import DQNConfig, RunSpec
from planners.dqn.train import Trainer


def run_settings(args: argparse.Namespace) -> tuple[RunSpec, DQNConfig]:
    spec = RunSpec(kind="map-moves", random_worlds=True, window_s=args.window_h * 3600.0, reward="efficiency",
                   energy_price=args.energy_price, steps=args.steps, seed=args.seed, eval_every=args.eval_every,
                   eval_worlds=args.eval_worlds, eval_family="validation", eval_seeds=[101],
                   eval_window_s=args.eval_window_h * 3600.0, checkpoint_every=args.steps, hover=None)
    cfg = DQNConfig(hidden=(256,), gamma=0.99, lr=3e-4, batch=64, memory=args.memory, target_every=1000,
                    train_every=args.train_every, learning_starts=2000, n_step=3, eps_decay=args.eps_decay,
                    eps_expt=0.05, envs=4, threads=1)
    return spec, cfg


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--steps", type=int, default=150_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--energy-price", type=float, default=0.05)
    p.add_argument("--window-h", type=float, default=2.0)
    p.add_argument("--eval-window-h", type=float, default=4.0)
    p.add_argument("--eval-every", type=int, default=12_500)
    p.add_argument("--eval-worlds", type=int, default=10)
    p.add_argument("--memory", type=int, default=30_000)
    p.add_argument("--train-every", type=int, default=4)
    p.add_argument("--eps-decay", type=float, default=0.97)
    args = p.parse_args(argv)
    spec, cfg = run_settings(args)
    t0 = time.perf_counter()
    last = [0.0]

    def progress(info: dict) -> None:
        if time.perf_counter() - last[0] > 30:
            last[0] = time.perf_counter()
            print(json.dumps({**info, "wall_s": round(last[0] - t0, 1)}), flush=True)

    command = [sys.executable, "-m", "planners.dqn.map_train", *(argv if argv is not None else sys.argv[1:])]
    trainer = Trainer(spec, cfg, args.out, command, progress)
    trainer.run()
    print(json.dumps({"done": True, "wall_s": round(time.perf_counter() - t0, 1), "best": trainer.best_score}))


if __name__ == "__main__":
    main()
