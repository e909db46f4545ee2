"""Planner discovery: the built-ins plus any installed package's ``collector_sim.planners`` entry
points (``name = "package.module:PlannerClass"``). The one planner loader: a registered name or a
``module:Class`` reference, for ``run``, ``compare`` and the service alike."""

from __future__ import annotations

import hashlib
from importlib import import_module
from importlib.metadata import entry_points
from pathlib import Path

from planners.base import Planner

ENTRY_POINT_GROUP = "collector_sim.planners"

BUILTIN = {
    "greedy": "planners.greedy:GreedyPlanner",
    "tsp": "planners.tsp:TSPPlanner",
    "lookahead": "planners.lookahead:LookaheadPlanner",
    "lookahead-end-game": "planners.end_game:LookaheadEndGamePlanner",
    "lookahead-macro": "planners.lookahead_macro:LookaheadMacroPlanner",
    "random": "planners.random_walk:RandomPlanner",
    "dqn": "planners.dqn.planner:DQNPlanner",
    "dqn-target": "planners.dqn.planner:DQNTargetPlanner",
    "dqn-target-no-end-game": "planners.dqn.planner:DQNTargetNoEndGamePlanner",
    "dqn-map": "planners.dqn.map_planner:DQNMapPlanner",
    "ppo-target": "planners.ppo.planner:PPOTargetPlanner",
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
        raise UnknownPlannerError(target, f"{target} is not a planners.base.Planner subclass")
    return cls


def split_spec(spec: str) -> tuple[str, Path | None]:
    """``NAME@MODEL`` -> (NAME, model path); a plain name or module:Class -> (it, None)."""
    name, at, model = spec.partition("@")
    if at and not (name and model):
        raise UnknownPlannerError(spec, f"{spec!r}: expected NAME@MODEL_FILE, e.g. dqn-target@runs/t/model")
    return name, Path(model) if at else None


def planner_class(name: str, extra: dict[str, str] | None = None) -> type[Planner]:
    """A planner class by registered name, by a name in ``extra`` (name -> module:Class), or by a
    ``module:Class`` reference; a ``@MODEL`` suffix is ignored here (see ``make_planner``)."""
    name = split_spec(name)[0]
    target = (extra or {}).get(name) or _targets().get(name)
    if target is None:
        if ":" in name:
            return load_reference(name)
        raise UnknownPlannerError(name)
    return load_reference(target)


def model_fingerprint(spec: str) -> str:
    """A digest of the model files the planner of ``spec`` loads ("" for a planner without a model):
    so a sweep can tell that a NAME or NAME@MODEL now names other weights."""
    name, model = split_spec(spec)
    stem = planner_class(name).model_stem(model)
    if stem is None:
        return ""
    digest = hashlib.sha256()
    for suffix in (".safetensors", ".json"):
        path = stem.with_suffix(suffix)
        digest.update(path.read_bytes() if path.is_file() else b"missing:" + suffix.encode())
    return digest.hexdigest()[:16]


def make_planner(spec: str, **options) -> Planner:
    """A planner from a spec: NAME, module:Class, or NAME@MODEL (a learned planner with that model file)."""
    name, model = split_spec(spec)
    if model is not None:
        if "model" in options:
            raise UnknownPlannerError(spec, f"{spec!r}: the model is given twice (@MODEL and model=)")
        options["model"] = model
    return planner_class(name)(**options)
