"""Planner discovery: the built-ins plus any installed package's ``collector_sim.planners`` entry
points (``name = "package.module:PlannerClass"``). The one planner loader: a registered name or a
``module:Class`` reference, for ``run``, ``compare`` and the service alike."""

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
    def __init__(self, name: str, why: str | None = None):
        self.name = name
        super().__init__(why or f"unknown planner {name!r}; available: {', '.join(planner_names())}")


def _targets() -> dict[str, str]:
    found = dict(BUILTIN)
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        found.setdefault(ep.name, ep.value)
    return found


def planner_names() -> list[str]:
    return sorted(_targets())


def load_reference(target: str) -> type[Planner]:
    """The Planner class that ``module:Class`` names (importable from sys.path)."""
    module, _, attr = target.partition(":")
    if not module or not attr:
        raise UnknownPlannerError(target, f"{target!r}: expected a planner name or module:Class")
    try:
        cls = getattr(import_module(module), attr)
    except (ImportError, AttributeError) as e:
        raise UnknownPlannerError(target, f"{target}: cannot be imported ({type(e).__name__}: {e})") from e
    if not (isinstance(cls, type) and issubclass(cls, Planner)):
        raise TypeError(f"{target} is not a planners.base.Planner subclass")
    return cls


def planner_class(name: str, extra: dict[str, str] | None = None) -> type[Planner]:
    """A planner class by registered name, by a name in ``extra`` (name -> module:Class), or by a
    ``module:Class`` reference."""
    target = (extra or {}).get(name) or _targets().get(name)
    if target is None:
        if ":" in name:
            return load_reference(name)
        raise UnknownPlannerError(name)
    return load_reference(target)


def make_planner(name: str, **options) -> Planner:
    return planner_class(name)(**options)
