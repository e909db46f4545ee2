"""tsp gives byte-identical results for a seed, for any number of relays, idle or under load
(issue #10): its local search above 20 relays is bounded by kicks and evaluated cells, not time."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import fast_tsp
import numpy as np
import pytest
from typer.testing import CliRunner

from planners.tsp import EXACT_MAX, _LocalSearch, nearest_neighbour_tour, solve_tour, tour_length
from simulator.app.cli import app
from simulator.scenario import load_scenario
from simulator.traffic import expand_relays

ROOT = Path(__file__).resolve().parent.parent
LARGE = ROOT / "scenarios" / "large.yaml"
runner = CliRunner()


def relay_cells(seed: int) -> list[tuple[int, int]]:
    """large.yaml's relay cells for ``seed``, drawn as build_traffic draws them."""
    s = load_scenario(LARGE).with_seed(seed)
    place = np.random.default_rng(np.random.SeedSequence(seed).spawn(4)[0])
    return [r.cell for r in expand_relays(s, place)]


def random_cells(n: int, seed: int, size: int = 50) -> list[tuple[int, int]]:
    rng = np.random.default_rng(seed)
    flat = rng.choice(size * size, size=n, replace=False)
    return [(int(c % size), int(c // size)) for c in flat]


class CpuHog:
    """Busy-loop processes beside the test (one per core), ended by their pid."""

    def __init__(self, count: int = 2):
        self.procs: list[subprocess.Popen] = []
        self.count = count

    def __enter__(self) -> CpuHog:
        for _ in range(self.count):
            self.procs.append(subprocess.Popen([sys.executable, "-c", "while True: pass"]))
        return self

    def __exit__(self, *exc) -> None:
        for p in self.procs:
            p.kill()
            p.wait(timeout=10)


def run_tsp(out: Path, seed: int = 6) -> tuple[bytes, bytes]:
    res = runner.invoke(app, ["run", str(LARGE), "-p", "tsp", "-s", str(seed), "-q", "--no-plots", "-o", str(out)])
    assert res.exit_code == 0, res.output
    return (out / "metrics.json").read_bytes(), (out / "trace.csv").read_bytes()


def test_large_yaml_tsp_is_byte_identical_for_a_seed_also_under_load(tmp_path):
    idle = run_tsp(tmp_path / "idle")
    with CpuHog() as hog:
        busy = run_tsp(tmp_path / "busy")
        assert all(p.poll() is None for p in hog.procs)  # the hogs really ran alongside
    assert busy == idle
    assert run_tsp(tmp_path / "other", seed=7)[0] != idle[0]


@pytest.mark.parametrize("n", [21, 40, 80])
def test_solve_tour_is_deterministic_for_any_relay_count_under_load(n):
    cells = random_cells(n, seed=n)
    first = solve_tour(cells)
    with CpuHog(1):
        again = solve_tour(cells)
    assert again == first
    assert sorted(first) == list(range(n)) and first[0] == 0 and first[1] < first[-1]


def test_local_search_is_as_good_as_fast_tsp_on_large_yaml():
    # fast-tsp's 0.2 s search (the planner before issue #10) found these lengths, in cells.
    fast_tsp_lengths = {1: 338, 2: 352, 3: 346, 4: 358, 5: 350}
    ours = {}
    for seed in fast_tsp_lengths:
        cells = relay_cells(seed)
        assert len(cells) == 50 > EXACT_MAX
        ours[seed] = tour_length(cells, solve_tour(cells))
    assert all(ours[k] <= 1.015 * v for k, v in fast_tsp_lengths.items()), ours
    assert sum(ours.values()) <= 1.005 * sum(fast_tsp_lengths.values()), ours


def test_local_search_improves_the_nearest_neighbour_tour_within_its_cell_budget():
    cells = random_cells(200, seed=3, size=100)
    pts = np.asarray(cells)
    d = np.abs(pts[:, None] - pts[None]).sum(-1)
    start = nearest_neighbour_tour(d)
    small = _LocalSearch(d, max_cells=2_000_000)
    tour = small.solve(start)
    assert small.left <= 0  # the budget, not convergence, stopped it
    assert sorted(tour) == list(range(200))
    assert small.cost(np.asarray(tour)) < small.cost(np.asarray(start))
    assert tour == _LocalSearch(d, max_cells=2_000_000).solve(start)  # same budget, same tour


def test_up_to_twenty_relays_the_tour_is_exact():
    cells = random_cells(12, seed=5, size=30)
    pts = np.asarray(cells)
    d = np.abs(pts[:, None] - pts[None]).sum(-1).tolist()
    exact = fast_tsp.compute_cost(fast_tsp.solve_tsp_exact(d), d)
    assert tour_length(cells, solve_tour(cells)) == exact
