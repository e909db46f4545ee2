"""Planner discovery: the built-ins plus any installed package's ``collector_sim.planners`` entry
points (``name = "package.module:PlannerClass"``)."""

from __future__ import annotations

from importlib import import_module
from importlib.metadata import entry_points

from planners.base import Planner

ENTRY_POINT_GROUP = "collector_sim.planners"

BUILTIN = {
    "greedy": "planners.greedy:GreedyPlanner",
    "tsp": "planners.tsp:TSPPlanner",
    "random": "planners.random_walk:RandomPlanner",
    "dqn": "planners.dqn.planner:DQNPlanner",
    "dqn-target": "planners.dqn.planner:DQNTargetPlanner",
}


class UnknownPlannerError(LookupError):
    def __init__(self, name: str):
        self.name = name
        super().__init__(f"unknown planner {name!r}; available: {', '.join(planner_names())}")


def _targets() -> dict[str, str]:
    found = dict(BUILTIN)
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        found.setdefault(ep.name, ep.value)
    return found


def planner_names() -> list[str]:
    return sorted(_targets())


def planner_class(name: str) -> type[Planner]:
    target = _targets().get(name)
    if target is None:
        raise UnknownPlannerError(name)
    module, _, attr = target.partition(":")
    cls = getattr(import_module(module), attr)
    if not (isinstance(cls, type) and issubclass(cls, Planner)):
        raise TypeError(f"planner {name!r} ({target}) is not a planners.base.Planner subclass")
    return cls


def make_planner(name: str, **options) -> Planner:
    return planner_class(name)(**options)
