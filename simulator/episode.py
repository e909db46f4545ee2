"""Run one episode of a scenario with a planner: the function the CLI, compare and tests share."""

from __future__ import annotations

from typing import Callable

from simulator.metrics import episode_metrics
from simulator.model import Actor, Simulation
from simulator.scenario import Scenario


def run_episode(
    scenario: Scenario,
    planner: Actor,
    *,
    record: bool = True,
    on_slot: Callable[[Simulation], None] | None = None,
) -> tuple[Simulation, dict]:
    if hasattr(planner, "reset"):
        planner.reset(seed=scenario.seed)
    sim = Simulation(scenario, planner, record=record, on_slot=on_slot).run()
    return sim, episode_metrics(sim)
