"""The Observation contract: what a planner sees at a decision point.

The same model is built by our simulator, sent by external simulators to the service (it *is*
the request body) and encoded by the Gymnasium env. It carries everything the shipped planners
need, so a planner asked over HTTP makes exactly the decisions it makes in-process.

Relays are given column-wise (one list per attribute) so batches are compact and cheap to encode.
"""

from __future__ import annotations

from functools import partial
from typing import Annotated, Callable

from pydantic import BaseModel, ConfigDict, Field, model_validator

from simulator import scenario_limits as L
from simulator.moves import MoveName

Cell = Annotated[list[Annotated[int, Field(ge=0)]], Field(min_length=2, max_length=2)]
NonNeg = Annotated[float, Field(ge=0)]
# A list reports its first wrong element only: a body of 100,000 wrong ones would otherwise cost
# seconds of validation and a reply of 100 MB (a review found it against the service).
FAIL_FAST = Field(fail_fast=True)


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)  # finite numbers only


class RelayTable(_Model):
    """Per-relay columns; every list has one entry per relay, in the same order."""

    id: Annotated[list[Annotated[int, Field(ge=0)]], FAIL_FAST]
    x: Annotated[list[Annotated[int, Field(ge=0)]], FAIL_FAST]
    y: Annotated[list[Annotated[int, Field(ge=0)]], FAIL_FAST]
    buffered_bits: Annotated[list[NonNeg], FAIL_FAST]
    capacity_bits: Annotated[list[Annotated[float, Field(gt=0)]], FAIL_FAST]
    collected_bits: Annotated[list[NonNeg], FAIL_FAST]
    last_collected_s: Annotated[list[NonNeg | None], FAIL_FAST] = Field(description="time of the last collection, null if never")
    last_visited_s: Annotated[list[NonNeg | None], FAIL_FAST] = Field(
        description="last time the mobile node was in range of the relay, null if never"
    )

    @model_validator(mode="after")
    def _same_lengths(self) -> RelayTable:
        n = len(self.id)
        for name in type(self).model_fields:
            if len(getattr(self, name)) != n:
                raise ValueError(f"relays.{name}: has {len(getattr(self, name))} entries, relays.id has {n}")
        if len(set(self.id)) != n:
            raise ValueError("relays.id: relay ids must be unique")
        return self

    def __len__(self) -> int:
        return len(self.id)


class Observation(_Model):
    grid_size: Annotated[int, Field(ge=2)]
    cell_m: Annotated[float, Field(gt=0, le=L.MAX_CELL_M)]
    time_s: Annotated[float, Field(ge=0, le=L.MAX_TIME_S)]
    horizon_s: Annotated[float, Field(gt=0, le=L.MAX_TIME_S)]
    slot_s: Annotated[float, Field(gt=0, le=L.MAX_CELL_M / L.MIN_SPEED_MPS)] = Field(description="duration of one move")
    position: Cell
    energy_j: NonNeg
    battery_j: Annotated[float, Field(gt=0, le=L.MAX_BATTERY_J)] = Field(description="battery capacity")
    move_energy_j: NonNeg = Field(description="energy of one north/east/south/west slot")
    hover_energy_j: NonNeg = Field(description="energy of one hover slot away from a safe spot")
    park_energy_j: NonNeg = Field(0.0, description="energy of one hover slot parked on a safe spot")
    rx_j_per_bit: Annotated[float, Field(ge=0, le=L.MAX_J_PER_BIT)] = 0.0
    link_rate_bps: Annotated[float, Field(gt=0, le=L.MAX_LINK_BPS)]
    range_cells: NonNeg
    recharge_below: Annotated[float, Field(gt=0, le=1)] = 1.0
    relays: RelayTable
    safe_spots: Annotated[list[Cell], Field(min_length=1), FAIL_FAST]
    allowed_moves: Annotated[list[MoveName], Field(min_length=1), FAIL_FAST]
    # The two a planner needs to weigh the episode's bits per joule to the horizon (the end game,
    # planners.end_game): without them it plays as it did before they existed.
    recharge_power_w: Annotated[float, Field(ge=L.MIN_RECHARGE_W, le=L.MAX_POWER_W)] | None = Field(
        None, description="the safe spots' charging power; null if not known")
    energy_used_j: Annotated[float, Field(ge=0, le=L.MAX_ENERGY_USED_J)] | None = Field(
        None, description="energy the mobile node has used since the episode began; null if not known")

    @model_validator(mode="after")
    def _consistent(self) -> Observation:
        m = self.grid_size

        def inside(cell: list[int], where: str) -> None:
            if cell[0] >= m or cell[1] >= m:
                raise ValueError(f"{where}: cell {cell} is outside the {m}x{m} grid")

        inside(self.position, "position")
        for i, spot in enumerate(self.safe_spots):
            inside(spot, f"safe_spots[{i}]")
        for i, (x, y) in enumerate(zip(self.relays.x, self.relays.y)):  # the body's own path: a column
            inside([x, y], f"relays.{'x' if x >= m else 'y'}[{i}]")
        if self.energy_j > self.battery_j * (1 + 1e-9):
            raise ValueError(f"energy_j: {self.energy_j} exceeds battery_j {self.battery_j}")
        if len(set(self.allowed_moves)) != len(self.allowed_moves):
            raise ValueError("allowed_moves: duplicates")
        x, y = self.position
        on_edge = not (0 < x < m - 1 and 0 < y < m - 1)  # inside, every move stays on the grid
        if on_edge and not any(0 <= x + v.delta[0] < m and 0 <= y + v.delta[1] < m for v in self.allowed_moves):
            raise ValueError(f"allowed_moves: none of {[v.value for v in self.allowed_moves]} keeps the node "
                             f"on the {m}x{m} grid from position {self.position}")
        return self


class Decision(_Model):
    """A planner's answer: the move and, when the planner has one, the cell it is heading to."""

    move: MoveName
    target: Cell | None = None
    target_kind: str | None = Field(None, description="'relay', 'safe_spot' or None")


# The slots every pydantic model instance has, set through their descriptors (one call each,
# about 40% less than ``object.__setattr__`` by name, on a path taken twice every slot).
_set_dict, _set_fields_set, _set_extra, _set_private = (
    BaseModel.__dict__[name].__set__ for name in ("__dict__", "__pydantic_fields_set__", "__pydantic_extra__", "__pydantic_private__")
)
_new = object.__new__
# Every trusted model has all fields set; sharing the set is safe (assignment only re-adds names).
_ALL_FIELDS = {c: set(c.model_fields) for c in (RelayTable, Observation, Decision)}


def _build(cls: type[BaseModel], fields_set: set[str], values: dict) -> BaseModel:
    m = _new(cls)
    _set_dict(m, values)
    _set_fields_set(m, fields_set)
    _set_extra(m, None)
    _set_private(m, None)
    return m


def trusted(cls: type[BaseModel], values: dict) -> BaseModel:
    """Build a model from values the caller guarantees valid and complete, skipping validation.

    Our own simulator builds an Observation every slot; validating what it just computed would
    cost more than the rest of the slot. Everything received from outside is validated.
    """
    every = _ALL_FIELDS.get(cls)
    return _build(cls, every if every is not None and len(values) == len(every) else set(values), values)


def trusted_builder(cls: type[BaseModel]) -> Callable[[dict], BaseModel]:
    """``trusted`` for one class and values that always set every field (no per-call checks: the
    simulator's path, twice a slot)."""
    return partial(_build, cls, _ALL_FIELDS[cls])
