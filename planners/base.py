"""The Planner contract.

A planner answers a Decision (a Move and, when it has one, the cell it heads to) for an
Observation. The shipped planners keep no memory between calls: everything they need is in the
observation, so a planner behind the HTTP service (any number of workers) decides exactly as the
same planner in-process. ``reset`` exists for planners that do keep state.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from pathlib import Path
from typing import ClassVar, Sequence

from simulator.moves import Move
from simulator.observation import Decision, Observation


class Planner(ABC):
    name: ClassVar[str]
    description: ClassVar[str]
    learned: ClassVar[bool] = False
    # True when ``decide_batch`` answers every observation as a freshly reset planner (same seed)
    # would, so the service may batch an episodic planner's stateless requests.
    fresh_batches: ClassVar[bool] = False
    # False when the planner reads an observation only while deciding on it and keeps nothing of
    # it for later (a list held only to tell, by identity, that a later observation has the same
    # one is fine): the simulator then hands it one Observation for the whole episode, its fields
    # set anew in place every slot, and ``relays.buffered_bits`` may be the simulator's own list,
    # changed in place between decisions (read it, never change it). Read from the planner's own
    # class: a subclass, which may keep what it is given, says it again to have it.
    keeps_observations: ClassVar[bool] = True
    # True when one decision costs about what lookahead's search costs (about 0.5 ms, growing with
    # the relays) instead of 0.01-0.05 ms: the service gives such planners smaller request limits.
    costly: bool = False
    # True when the planner encodes observations as the learned planners do (per-layout encoder
    # tables of grid_size^2 x (relays + 1) cells; the target planners, MacroPlanner, lookahead-macro
    # among them): the service bounds those tables as for a learned planner (max_learned_table_cells).
    encoder_tables: ClassVar[bool] = False
    model_version: str | None = None
    # A learned planner loads the model models_dir / default_model unless given model=PATH.
    models_dir: ClassVar[Path | None] = None
    default_model: ClassVar[str | None] = None

    @classmethod
    def model_stem(cls, model: str | Path | None = None) -> Path | None:
        """The stem of the model files an instance made with ``model`` loads (None: no model)."""
        if model is not None:
            return Path(model)
        if cls.models_dir is None or cls.default_model is None:
            return None
        return cls.models_dir / cls.default_model

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode. Stateless planners need not override this."""

    @abstractmethod
    def decide(self, observation: Observation) -> Decision:
        """The Decision for ``observation`` (a ``Decision``: the simulator reads its fields directly)."""

    def act(self, observation: Observation) -> Move:
        return self.decide(observation).move

    def decide_batch(self, observations: Sequence[Observation]) -> list[Decision]:
        """Decide for many observations; learned planners override this with one forward pass."""
        return [self.decide(o) for o in observations]


class SeededPlanner(Planner):
    """A planner whose only episode state is its seed: its random draws depend on the seed and the
    observation alone, so each observation is answered as by a fresh planner, in-process or over HTTP."""

    fresh_batches = True
    seed: int = 0

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self.seed = seed
