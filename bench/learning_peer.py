"""A learning peer for our DQN: MaskablePPO (sb3-contrib) trained at the same budget, on the same env,
worlds and seeds, and both evaluated through our planner classes.

    python bench/learning_peer.py --steps 100000 --seed 2 --out runs/peer

1. Trains ``dqn-target`` with ``planners.dqn.train.Trainer`` on the run settings and learner
   config the shipped ``dqn-target`` model records (its ``model.json``: reward, price, windows,
   encoding, hover rule, the margin loss, every DQNConfig field), and MaskablePPO with
   ``planners.ppo.train`` on the same env settings (its own learner defaults). Both run on random
   training worlds from the same episode generator (``SeedSequence(seed).spawn(3)[2]``, see
   planners/ppo/train.py), for ``--steps`` env steps (macros) each, one after the other, each in a
   fresh process (its wall time and peak RSS are reported). The final model of each is used (no
   selection).
2. Evaluates, whole horizon, through ``DQNTargetNoEndGamePlanner(model=...)`` (the learner alone) and
   ``PPOTargetPlanner(model=...)`` with ``simulator.episode.run_episode(record=False)``: the first
   ``--worlds`` (48) worlds of ``world_family("validation")``, each on ``--world-seeds`` (2) paired
   seeds (the world's seed + 0, 1, ..., as ``collector-sim compare`` numbers them), which is the
   family and the episodes models are selected on; and the shipped scenario files on
   ``--file-seeds``. Greedy and the shipped ``dqn-target`` model are the references. (Until
   2026-12-24 the default was 20 worlds, one episode each: there one world-seed, where PPO
   happened to settle by the relay with three times the others' inflow, decided the ratio of the
   means, 0.894 with it and 1.48 without it.)
3. Prints one JSON line: per learner the mean bits/J, the mean collection ratio, depletions and the
   geometric mean of the per-episode bits/J ratio to greedy, on the validation family and per file,
   and ours/PPO ratios of those means.

``--dqn-model`` / ``--ppo-model`` skip the training of that learner and evaluate the given model.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import resource
import sys
import tempfile
import time
from functools import lru_cache
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FILES = ["diurnal", "migration", "burst", "static", "paper", "large"]
SHIPPED_DQN = ROOT / "planners" / "dqn" / "models" / "target"


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


ENV_SETTINGS = ("window_s", "end_window_p", "reward", "energy_price", "drop_penalty", "world_episodes", "hover",
                "encoding", "price_share", "macro_switch")


def _shipped_settings() -> tuple[dict, dict]:
    """The run spec and learner config the shipped dqn-target model was trained with."""
    meta = json.loads(SHIPPED_DQN.with_suffix(".json").read_text(encoding="utf-8"))
    return meta["run"], meta["config"]


def _train_dqn(steps: int, seed: int, out: str, queue) -> None:
    from planners.dqn.config import DQNConfig, RunSpec
    from planners.dqn.train import Trainer

    run, config = _shipped_settings()
    spec = RunSpec.from_json({**run, "steps": steps, "seed": seed, "eval_every": steps + 1, "eval_scenarios": [],
                              "eval_worlds": 0, "checkpoint_every": steps + 1, "random_worlds": True})
    command = ["python", "bench/learning_peer.py", "--steps", str(steps), "--seed", str(seed)]
    t0 = time.perf_counter()
    trainer = Trainer(spec, DQNConfig.from_json(config), Path(out), command)
    trainer.run()
    queue.put({"wall_s": round(time.perf_counter() - t0, 1), "peak_rss_mb": round(_peak_rss_mb(), 1),
               "model": str(Path(out) / "model")})


def _train_ppo(steps: int, seed: int, out: str, queue) -> None:
    from planners.ppo.train import PPOSpec, train

    run, _ = _shipped_settings()
    settings = {k: run[k] for k in ENV_SETTINGS if k in run}
    if not settings.get("encoding"):  # "": the kind's own encoding
        settings.pop("encoding", None)
    spec = PPOSpec(steps=steps, seed=seed, **settings)
    command = ["python", "bench/learning_peer.py", "--steps", str(steps), "--seed", str(seed)]
    model = train(spec, Path(out), command)
    queue.put({"wall_s": round(model.wall_s, 1), "peak_rss_mb": round(_peak_rss_mb(), 1),
               "model": str(Path(out) / "model"), "slots_per_macro": round(model.slots_per_macro, 2)})


def _in_child(fn, *args) -> dict:
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    p = ctx.Process(target=fn, args=(*args, queue))
    p.start()
    result = queue.get()
    p.join()
    if p.exitcode != 0:
        raise RuntimeError(f"{fn.__name__} failed (exit {p.exitcode})")
    result["steps_per_s"] = round(args[0] / result["wall_s"], 1) if result["wall_s"] else None
    return result


# --- evaluation (one task = one planner on one scenario) ------------------------------------------

@lru_cache(maxsize=4)
def _family(n: int):
    from planners.dqn.worlds import world_family

    return world_family("validation", n)


@lru_cache(maxsize=16)
def _planner_cls(kind: str):
    if kind == "greedy":
        from planners.greedy import GreedyPlanner

        return GreedyPlanner
    if kind == "dqn":  # the learners compared, so without dqn-target's end game (ppo-target has none)
        from planners.dqn.planner import DQNTargetNoEndGamePlanner

        return DQNTargetNoEndGamePlanner
    from planners.ppo.planner import PPOTargetPlanner

    return PPOTargetPlanner


def _episode(task: tuple) -> tuple:
    label, kind, model, where, n, index, seed = task
    import torch

    torch.set_num_threads(1)
    from simulator.episode import run_episode
    from simulator.scenario import load_scenario

    cls = _planner_cls(kind)
    planner = cls() if model is None else cls(model=model)
    if where == "validation":
        world = _family(n)[index]
        scenario = world.with_seed(world.seed + seed)
    else:
        scenario = load_scenario(ROOT / "scenarios" / f"{where}.yaml").with_seed(seed)
    _, m = run_episode(scenario, planner, record=False)
    return label, where, (index, seed), m["bits_per_joule"], m["collection_ratio"], bool(m["depleted"])


def _summary(rows: list[tuple], greedy: dict) -> dict:
    bpj = np.array([r[3] for r in rows])
    ratio = np.array([r[4] for r in rows])
    rel = [r[3] / greedy[(r[1], r[2])] for r in rows if greedy.get((r[1], r[2]), 0) > 0 and r[3] > 0]
    return {"bits_per_joule": round(float(bpj.mean()), 3), "collection_ratio": round(float(ratio.mean()), 4),
            "depletions": int(sum(r[5] for r in rows)), "n": len(rows),
            "bpj_vs_greedy_geomean": round(float(np.exp(np.mean(np.log(rel)))), 3) if rel else None}


def evaluate(models: dict[str, tuple[str, str | None]], worlds: int, world_seeds: int, files: list[str],
             seeds: list[int], workers: int) -> dict:
    tasks = []
    for label, (kind, model) in models.items():
        tasks += [(label, kind, model, "validation", worlds, i, j) for i in range(worlds) for j in range(world_seeds)]
        tasks += [(label, kind, model, f, 0, 0, s) for f in files for s in seeds]
    if workers > 1:
        with mp.get_context("spawn").Pool(workers) as pool:
            rows = pool.map(_episode, tasks, chunksize=1)
    else:
        rows = [_episode(t) for t in tasks]
    greedy = {(r[1], r[2]): r[3] for r in rows if r[0] == "greedy"}
    out: dict = {"validation": {}, "files": {f: {} for f in files}}
    for label in models:
        mine = [r for r in rows if r[0] == label]
        out["validation"][label] = _summary([r for r in mine if r[1] == "validation"], greedy)
        for f in files:
            out["files"][f][label] = _summary([r for r in mine if r[1] == f], greedy)
    return out


def _ratio(a, b):
    return round(a / b, 3) if a is not None and b else None


def _seeds(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi or lo) + 1))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100_000, help="env steps (macros) per learner")
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--worlds", type=int, default=48, help="first N worlds of the validation family")
    ap.add_argument("--world-seeds", type=int, default=2, help="paired episodes per validation world")
    ap.add_argument("--files", default=",".join(FILES), help="shipped scenario names ('' for none)")
    ap.add_argument("--file-seeds", default="1-5")
    ap.add_argument("--workers", type=int, default=2, help="evaluation processes")
    ap.add_argument("--out", type=Path, default=None, help="run folder (default: a temporary one)")
    ap.add_argument("--dqn-model", default=None, help="evaluate this dqn-target model instead of training one")
    ap.add_argument("--ppo-model", default=None, help="evaluate this ppo-target model instead of training one")
    args = ap.parse_args(argv)
    if min(args.worlds, args.world_seeds, args.steps, args.workers) < 1:
        ap.error("--worlds, --world-seeds, --steps and --workers must be at least 1")
    files = [f for f in args.files.split(",") if f]
    unknown = sorted(set(files) - set(FILES))
    if unknown:
        ap.error(f"--files: {', '.join(unknown)} not among the shipped scenarios {', '.join(FILES)}")
    out = args.out or Path(tempfile.mkdtemp(prefix="learning-peer-"))
    seeds = _seeds(args.file_seeds)
    t0 = time.perf_counter()
    train = {}
    if args.dqn_model is None:
        train["dqn"] = _in_child(_train_dqn, args.steps, args.seed, str(out / "dqn"))
    if args.ppo_model is None:
        train["ppo"] = _in_child(_train_ppo, args.steps, args.seed, str(out / "ppo"))
    dqn_model = args.dqn_model or train["dqn"]["model"]
    ppo_model = args.ppo_model or train["ppo"]["model"]
    t1 = time.perf_counter()
    models = {"greedy": ("greedy", None), "dqn": ("dqn", dqn_model), "ppo": ("ppo", ppo_model),
              "dqn-target-shipped": ("dqn", str(SHIPPED_DQN))}
    ev = evaluate(models, args.worlds, args.world_seeds, files, seeds, args.workers)
    v = ev["validation"]
    result = {
        "bench": "learning_peer", "steps": args.steps if train else None, "seed": args.seed, "worlds": args.worlds,
        "world_seeds": args.world_seeds,
        "file_seeds": seeds, "out": str(out), "train": train, "eval_wall_s": round(time.perf_counter() - t1, 1),
        "wall_s": round(time.perf_counter() - t0, 1), **ev,
        "ratio_ours_over_ppo": {
            "validation_bits_per_joule": _ratio(v["dqn"]["bits_per_joule"], v["ppo"]["bits_per_joule"]),
            "validation_collection_ratio": _ratio(v["dqn"]["collection_ratio"], v["ppo"]["collection_ratio"]),
            "validation_bpj_vs_greedy": _ratio(v["dqn"]["bpj_vs_greedy_geomean"], v["ppo"]["bpj_vs_greedy_geomean"]),
            "files_bits_per_joule": {f: _ratio(ev["files"][f]["dqn"]["bits_per_joule"],
                                               ev["files"][f]["ppo"]["bits_per_joule"]) for f in files},
        },
    }
    print(json.dumps(result, separators=(",", ":")), flush=True)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    raise SystemExit(main())
