"""The end game by rollouts (``planners.end_game``, which ``dqn-target`` plays) in front of any planner.

    python bench/endgame_rollout.py --files scenarios/paper.yaml --seeds 50 --margin 0.001
    python bench/endgame_rollout.py --worlds 96 --world-seeds 2 --margin 0.001
    python bench/endgame_rollout.py --worlds 50 --family test --margin 0.001
    python bench/endgame_rollout.py --base lookahead --files scenarios/paper.yaml --seeds 50 --oracle

Each episode is played twice, by ``--base`` (a planner without an end game of its own; by default
``dqn-target-no-end-game``, so the pair is ``dqn-target`` without and with it) and by the same
planner with the end game of ``--window`` slots, ``--margin`` and ``--rollout`` policy in front.
The end game's model is the fluid one of ``planners.end_game``, built from the Observation;
``--oracle`` replaces it by the simulator itself (the episode replayed from its start with the
moves so far, so the rollouts see the traffic that will really come): an upper bound on what an
end game by one-move rollouts of that policy can gain.

Prints one JSON line: per file (or for the world family) the base's and the end game's mean
bits/J and collection ratio, depletions, the paired difference in bits/J with its 95% CI
(normal), and the mean relative difference with its bootstrap 2.5% point (as ``floor --pooled``).
Results: docs/dqn.md, "An end game by rollouts".
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from planners.end_game import EndGame  # noqa: E402
from planners.registry import make_planner  # noqa: E402
from simulator.metrics import episode_metrics  # noqa: E402
from simulator.model import Simulation  # noqa: E402
from simulator.moves import Move  # noqa: E402
from simulator.observation import Observation  # noqa: E402
from simulator.scenario import Scenario, load_scenario  # noqa: E402

class OracleModel:
    """The simulator itself: the episode replayed from its start, then the candidate and ``policy``."""

    def __init__(self, scenario: Scenario, moves: list[Move]):
        self.scenario, self.moves = scenario, moves

    def outcome(self, first: Move, policy) -> tuple[float, float]:
        sim = Simulation(self.scenario, None, record=False)
        obs = sim.begin()
        for mv in self.moves:
            obs = sim.step(mv)
        obs = sim.step(first)
        if hasattr(policy, "reset"):
            policy.reset()
        while obs is not None:
            obs = sim.step(policy.decide(obs).move)
        m = episode_metrics(sim)
        return m["bits_per_joule"], m["data_collected_bits"]


class EndGameBench:
    """``base`` outside the window; inside it, ``planners.end_game.EndGame``'s better move (in the
    fluid model, or with ``oracle`` in the simulator itself)."""

    keeps_observations = True

    def __init__(self, scenario: Scenario, base: str, rollout: str, window: int, margin: float, oracle: bool,
                 keep_bits: bool = False):
        self.scenario, self.oracle = scenario, oracle
        self.base = make_planner(base)
        self.end_game = EndGame(window, margin, make_planner(rollout), keep_bits)
        self.moves: list[Move] = []

    def reset(self, seed: int | None = None) -> None:
        self.moves = []
        if hasattr(self.base, "reset"):
            self.base.reset(seed=seed)

    def decide(self, obs: Observation):
        model = OracleModel(self.scenario, self.moves) if self.oracle and self.end_game.in_window(obs) else None
        d = self.end_game.decide(obs, self.base.decide(obs), model)
        self.moves.append(Move(d.move))
        return d


def episode(job: tuple) -> tuple:
    path, seed, base, args = job
    s = load_scenario(path).with_seed(seed)
    out = []
    for end_game in (False, True):
        planner = EndGameBench(s, base, args["rollout"], args["window"], args["margin"], args["oracle"], args["keep_bits"]) if end_game else make_planner(base)
        if hasattr(planner, "reset"):
            planner.reset(seed=s.seed)
        m = episode_metrics(Simulation(s, planner, record=False).run())
        out.append((m["bits_per_joule"], m["collection_ratio"], bool(m["depleted"])))
    return path, seed, out


def summary(rows: list[tuple]) -> dict:
    base = np.array([r[2][0] for r in rows], dtype=float)
    end = np.array([r[2][1] for r in rows], dtype=float)
    diff = end[:, 0] - base[:, 0]
    rel = end[:, 0] / np.maximum(base[:, 0], 1e-12) - 1
    se = diff.std(ddof=1) / np.sqrt(len(diff)) if len(diff) > 1 else float("nan")
    boot = np.random.default_rng(0).choice(rel, (2000, len(rel))).mean(axis=1)
    return {
        "episodes": len(rows),
        "base": {"bits_per_joule": round(base[:, 0].mean(), 3), "collection": round(base[:, 1].mean(), 4), "depletions": int(base[:, 2].sum())},
        "end_game": {"bits_per_joule": round(end[:, 0].mean(), 3), "collection": round(end[:, 1].mean(), 4), "depletions": int(end[:, 2].sum())},
        "diff_bits_per_joule": round(diff.mean(), 3), "diff_ci": [round(diff.mean() - 1.96 * se, 3), round(diff.mean() + 1.96 * se, 3)],
        "relative": round(rel.mean(), 5), "relative_ci_low": round(float(np.percentile(boot, 2.5)), 5),
        "changed": int(np.sum(np.abs(diff) > 1e-9)),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--base", default="dqn-target-no-end-game", help="a planner without an end game of its own")
    p.add_argument("--rollout", default="lookahead")
    p.add_argument("--window", type=int, default=100, help="slots before the horizon where the end game plays")
    p.add_argument("--margin", type=float, default=0.0, help="relative gain another move needs over the base's")
    p.add_argument("--keep-bits", action="store_true", help="play no move that collects fewer bits than the base's (predicted)")
    p.add_argument("--oracle", action="store_true", help="roll out in the simulator itself (hindsight of the traffic)")
    p.add_argument("--files", default="", help="comma-separated scenario files, each on --seeds seeds 1..N")
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--worlds", type=int, default=0, help="the first N worlds of --family (24 h)")
    p.add_argument("--family", default="validation", choices=["validation", "test"], help="the selector, or the report's family")
    p.add_argument("--world-seeds", type=int, default=1, help="paired seeds per world (its seed + 0, 1, ...)")
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args()
    opts = {k: getattr(args, k) for k in ("rollout", "window", "margin", "oracle", "keep_bits")}
    jobs = [(f, seed, args.base, opts) for f in args.files.split(",") if f for seed in range(1, args.seeds + 1)]
    with tempfile.TemporaryDirectory(prefix="endgame-worlds-") as tmp:
        if args.worlds:
            from planners.dqn.worlds import world_family

            for w in world_family(args.family, args.worlds):
                (Path(tmp) / f"{w.name}.yaml").write_text(json.dumps(w.model_dump(mode="json")))
                jobs += [(str(Path(tmp) / f"{w.name}.yaml"), w.seed + k, args.base, opts) for k in range(args.world_seeds)]
        with ProcessPoolExecutor(args.workers) as pool:
            rows = list(pool.map(episode, jobs))
    report = {"settings": {"base": args.base, **opts}}
    for f in [f for f in args.files.split(",") if f]:
        report[f] = summary([r for r in rows if r[0] == f])
    if args.worlds:
        report[args.family] = summary([r for r in rows if "endgame-worlds-" in r[0]])
    print(json.dumps(report))


if __name__ == "__main__":
    main()
