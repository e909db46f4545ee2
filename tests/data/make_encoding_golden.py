"""Regenerate ``tests/data/encoding_golden.npz``: fixed observations -> DQN features, masks, candidates.

The shipped models were trained on these features and simulation traces depend on them, so the
encoder must reproduce them bit for bit (``tests/test_dqn_encoding.py`` checks it and never writes
this file). Run this only when an encoding deliberately changes (with a new encoding version):

    .venv/bin/python tests/data/make_encoding_golden.py

Observations are recorded from the shipped scenarios (several seeds, greedy and random moves,
spread over the first hours) and from random training worlds, plus hand-made edge cases (no hover,
K = 0, K = 1, K > 8, on a safe spot, low or no energy, relays never collected, empty buffers, no
energy cost, a grid corner, a grid too big to tabulate). They are stored as their JSON, so the test
rebuilds exactly the observations the golden numbers came from (a change to the simulator or to
``planners.dqn.worlds`` changes what a regeneration records, never what the test reads).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from planners.dqn.worlds import random_world  # noqa: E402
from planners.greedy import GreedyPlanner  # noqa: E402
from planners.random_walk import RandomPlanner  # noqa: E402
from simulator.model import Simulation  # noqa: E402
from simulator.moves import Move  # noqa: E402
from simulator.observation import Observation  # noqa: E402
from simulator.scenario import load_scenario  # noqa: E402

GOLDEN = Path(__file__).with_name("encoding_golden.npz")
SCENARIOS = sorted((ROOT / "scenarios").glob("*.yaml"))


def record(scenario, planner, count: int, slots: int) -> list[str]:
    """JSON of ``count`` observations spread over the first ``slots`` decisions of a run."""
    sim = Simulation(scenario, None, record=False)
    seen: list[str] = []
    obs = sim.begin()
    while obs is not None and len(seen) < slots:
        seen.append(obs.model_dump_json())
        obs = sim.step(planner.decide(obs).move)
    step = max(1, len(seen) // count)
    return seen[::step][:count]


def _relay_subset(obs: Observation, keep: list[int]) -> Observation:
    cols = obs.relays.model_dump()
    return obs.model_copy(update={"relays": type(obs.relays)(**{k: [v[i] for i in keep] for k, v in cols.items()})})


def edge_cases(obs: Observation, rng: np.random.Generator) -> list[Observation]:
    """Copies of one observation that reach the rarer branches of the encoders."""
    rel = obs.relays
    k = len(rel.id)
    out = [obs.model_copy(update={"energy_j": obs.battery_j * f}) for f in (0.0, 0.002, 0.01, 0.05)]
    never = rel.model_copy(update={"last_collected_s": [None] * k})
    out.append(obs.model_copy(update={"relays": never, "time_s": float(rng.uniform(0, 2 * obs.horizon_s))}))
    halves = [None if i % 2 else t for i, t in enumerate(rel.last_collected_s)]
    some = rel.model_copy(update={"last_collected_s": halves})
    out.append(obs.model_copy(update={"relays": some}))
    out.append(obs.model_copy(update={"relays": rel.model_copy(update={"buffered_bits": [0.0] * k})}))
    no_hover = [m for m in obs.allowed_moves if m is not Move.hover] or [Move.north]
    out.append(obs.model_copy(update={"allowed_moves": no_hover}))
    out.append(obs.model_copy(update={"allowed_moves": no_hover, "energy_j": obs.battery_j * 0.01}))
    out.append(obs.model_copy(update={"allowed_moves": [Move.south, Move.hover]}))
    out.append(obs.model_copy(update={"rx_j_per_bit": 0.0, "hover_energy_j": 0.0, "move_energy_j": 0.0}))
    spot = list(obs.safe_spots[int(rng.integers(len(obs.safe_spots)))])
    out.append(obs.model_copy(update={"position": spot}))
    out.append(obs.model_copy(update={"position": spot, "energy_j": obs.battery_j * 0.001}))
    corner = [obs.grid_size - 1, 0]
    out.append(obs.model_copy(update={"position": corner, "energy_j": 0.0}))
    out.append(obs.model_copy(update={"position": [0, obs.grid_size - 1], "allowed_moves": no_hover}))
    if k:
        out.append(_relay_subset(obs, [int(rng.integers(k))]))
        out.append(_relay_subset(obs, []))
        full = rel.model_copy(update={"buffered_bits": list(rel.capacity_bits)})
        out.append(obs.model_copy(update={"relays": full}))
    out.append(obs.model_copy(update={"grid_size": 10**7}))  # too big to tabulate per cell
    return out


def golden_observations() -> tuple[list[str], list[bool]]:
    """The observations' JSON, and which of them are hand-made edge cases (not recorded)."""
    rng = np.random.default_rng(2026)
    found: list[str] = []
    for path in SCENARIOS:
        s = load_scenario(path)
        for seed in (s.seed, s.seed + 11):
            t = s.with_seed(seed).model_copy(update={"horizon_s": min(s.horizon_s, 8 * 3600.0)})
            found += record(t, GreedyPlanner(), 12, 2000)
            found += record(t, RandomPlanner(seed=seed), 6, 2000)
    for i in range(6):
        w = random_world(rng, horizon_s=3 * 3600.0, hover=bool(i % 3))
        found += record(w, GreedyPlanner() if i % 2 else RandomPlanner(seed=i), 10, 1000)
    base = [Observation.model_validate_json(j) for j in found]
    edges = [e.model_dump_json() for o in base[::9] for e in edge_cases(o, rng)]
    return found + edges, [False] * len(found) + [True] * len(edges)


def encode_all(observations: list[Observation]) -> dict[str, np.ndarray]:
    """Everything the golden file holds for these observations, from the encoder as it is now."""
    from planners.dqn import encoding as enc

    n = len(observations)
    moves = [enc.encode_moves(o) for o in observations]
    targets = [enc.encode_targets(o) for o in observations]
    cand = np.full((n, enc.CANDIDATES), -1, dtype=np.int64)
    for i, (_, _, c) in enumerate(targets):
        cand[i, : len(c)] = c
    return {
        "moves_features": np.stack([f for f, _ in moves]),
        "moves_mask": np.stack([m for _, m in moves]),
        "move_mask": np.stack([enc.move_mask(o) for o in observations]),
        "targets_features": np.stack([f for f, _, _ in targets]),
        "targets_mask": np.stack([m for _, m, _ in targets]),
        "candidates": cand,
        "n_candidates": np.array([len(c) for _, _, c in targets], dtype=np.int64),
    }


def main() -> None:
    texts, edge = golden_observations()
    observations = [Observation.model_validate_json(t) for t in texts]
    data = encode_all(observations)
    np.savez_compressed(GOLDEN, observations=np.array(texts), edge_case=np.array(edge), **data)
    print(f"{GOLDEN}: {len(texts)} observations, {GOLDEN.stat().st_size} bytes")


if __name__ == "__main__":
    main()
