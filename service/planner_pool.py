"""The planners one worker serves: every registered planner, built once at start-up and reused.

A planner that fails to load (import error, missing or corrupt checkpoint) is kept as an
``unavailable`` entry with the reason, so requests for it get 503 while the others keep working.

*Episodic* planners (they override ``reset``: ``random`` takes the episode's seed there,
``dqn-target``, ``ppo-target`` and ``lookahead-macro`` keep the target they fly to) never share state between requests: a stateless
request gets a fresh shallow copy (the loaded network is shared, read-only), reset with the request's
seed; a session (service.sessions) keeps its own copy for the whole episode.
"""

from __future__ import annotations

import copy
import inspect
import logging
from dataclasses import dataclass
from pathlib import Path

from planners.base import Planner
from planners.registry import planner_class, planner_names
from simulator.moves import MOVE_ORDER

log = logging.getLogger("collector_sim.service")

MODEL_PARAMETERS = ("model_path", "model", "checkpoint", "path")


class PlannerUnavailable(Exception):
    def __init__(self, name: str, reason: str):
        self.name, self.reason = name, reason
        super().__init__(f"planner {name!r} is unavailable: {reason}")


class PlannerNotFound(LookupError):
    def __init__(self, name: str, available: list[str]):
        self.name = name
        super().__init__(f"unknown planner {name!r}; available: {', '.join(available)}")


@dataclass
class PlannerEntry:
    name: str
    planner: Planner | None = None
    error: str | None = None
    description: str = ""
    learned: bool = False
    costly: bool = False  # Planner.costly of the loaded planner: the service's smaller limits apply
    encoder_tables: bool = False  # a learned planner's encoder tables are built for each layout (limits.py)
    episodic: bool = False
    end_game: object | None = None  # the planner's planners.end_game.EndGame: its rollouts are bounded (limits.py)
    moves: tuple[str, ...] = tuple(m.value for m in MOVE_ORDER)

    @property
    def model_version(self) -> str | None:
        return None if self.planner is None else getattr(self.planner, "model_version", None)

    def info(self) -> dict:
        return {
            "name": self.name,
            "description": self.description,
            "learned": self.learned,
            "model_version": self.model_version,
            "allowed_moves": list(self.moves),
            "episodic": self.episodic,
            "available": self.planner is not None,
            "error": self.error,
        }

    def fresh(self, seed: int | None) -> Planner:
        """A planner for one episode (episodic planners) or the shared one (stateless planners)."""
        if not self.episodic:
            return self.planner
        planner = copy.copy(self.planner)
        planner.reset(seed=seed)
        return planner


def _construct(cls: type[Planner], name: str, model_path: Path | None) -> Planner:
    if model_path is None:
        return cls()
    params = inspect.signature(cls).parameters
    for p in MODEL_PARAMETERS:
        if p in params:
            return cls(**{p: model_path})
    raise TypeError(f"a model path is configured for {name!r} but {cls.__name__} takes none")


class PlannerPool:
    def __init__(self, model_paths: dict[str, Path] | None = None, extra: dict[str, str] | None = None,
                 only: list[str] | None = None):
        self.model_paths = dict(model_paths or {})
        self.extra = dict(extra or {})
        self.only = list(only or [])
        self.entries: dict[str, PlannerEntry] = {}

    def names(self) -> list[str]:
        registered = set(self.only) if self.only else set(planner_names())
        return sorted(registered | set(self.extra))

    def load(self) -> PlannerPool:
        for name in self.names():
            self.entries[name] = self._load_one(name)
        return self

    def _load_one(self, name: str) -> PlannerEntry:
        entry = PlannerEntry(name=name)
        try:
            cls = planner_class(name, self.extra)
            entry.description = getattr(cls, "description", "")
            entry.learned = bool(getattr(cls, "learned", False))
            entry.encoder_tables = entry.learned or bool(getattr(cls, "encoder_tables", False))
            entry.episodic = cls.reset is not Planner.reset
            entry.planner = _construct(cls, name, self.model_paths.get(name))
            entry.costly = bool(getattr(entry.planner, "costly", False))
            entry.end_game = getattr(entry.planner, "end_game", None)
            moves = getattr(entry.planner, "moves", None) or getattr(cls, "moves", None)
            if moves:
                entry.moves = tuple(getattr(m, "value", m) for m in moves)
        except Exception as e:  # any failure of a plugin or checkpoint makes only this planner 503
            entry.planner, entry.error = None, f"{type(e).__name__}: {e}"
            log.warning("planner %s failed to load: %s", name, entry.error)
        return entry

    def entry(self, name: str) -> PlannerEntry:
        entry = self.entries.get(name)
        if entry is None:
            raise PlannerNotFound(name, sorted(self.entries))
        if entry.planner is None:
            raise PlannerUnavailable(name, entry.error or "not loaded")
        return entry

    def get(self, name: str, seed: int | None = None) -> tuple[PlannerEntry, Planner]:
        entry = self.entry(name)
        return entry, entry.fresh(seed)

    def ready(self) -> list[str]:
        return [n for n, e in self.entries.items() if e.planner is not None]
