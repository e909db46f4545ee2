"""The Scenario contract: one validated description of a world, loaded from YAML.

Every model is strict and rejects unknown keys, so a typo in a scenario file is an error that
names the field instead of a silently ignored setting.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Annotated, Literal, Union

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from simulator.moves import Move, MoveName

Cell = Annotated[list[Annotated[int, Field(ge=0)]], Field(min_length=2, max_length=2)]
PositiveFloat = Annotated[float, Field(gt=0)]
NonNegFloat = Annotated[float, Field(ge=0)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class Grid(Strict):
    size: Annotated[int, Field(ge=2, le=500, description="M: the grid has M x M cells")]
    cell_m: PositiveFloat = Field(description="X: side of one cell in metres")


# --- traffic profiles: per-node packet rate (packets/s) as a function of time ----------------


class ConstantTraffic(Strict):
    profile: Literal["constant"]
    rate: NonNegFloat = Field(description="packets per second per node")


class DiurnalTraffic(Strict):
    """rate(t) = mean_rate * (1 + amplitude * cos(2 pi (t - peak) / period))."""

    profile: Literal["diurnal"]
    mean_rate: NonNegFloat
    amplitude: Annotated[float, Field(ge=0, le=1)] = 0.8
    peak_hour: Union[Annotated[float, Field(ge=0, lt=24)], Literal["random"]] = 12.0
    period_s: PositiveFloat = 86400.0


class BurstyTraffic(Strict):
    """Two-state (off/on) Markov-modulated rate; state durations are exponential."""

    profile: Literal["bursty"]
    base_rate: NonNegFloat
    burst_rate: NonNegFloat
    mean_on_s: PositiveFloat
    mean_off_s: PositiveFloat


class PiecewiseTraffic(Strict):
    """A table of [time_s, rate] points; the rate holds (step) or is interpolated (linear)."""

    profile: Literal["piecewise"]
    points: Annotated[
        list[Annotated[list[NonNegFloat], Field(min_length=2, max_length=2)]], Field(min_length=1)
    ]
    interpolation: Literal["step", "linear"] = "step"
    period_s: PositiveFloat | None = None

    @model_validator(mode="after")
    def _times_increasing(self) -> PiecewiseTraffic:
        times = [p[0] for p in self.points]
        if any(b <= a for a, b in zip(times, times[1:])):
            raise ValueError("points: times must be strictly increasing")
        if times[0] != 0:
            raise ValueError("points: the first point must be at time 0")
        return self


Traffic = Annotated[
    Union[ConstantTraffic, DiurnalTraffic, BurstyTraffic, PiecewiseTraffic],
    Field(discriminator="profile"),
]


class Cluster(Strict):
    relay: Cell | None = Field(None, description="relay cell [x, y]; drawn from the seed if absent")
    count: Annotated[int, Field(ge=1)] = Field(1, description="replicate this cluster (random relays)")
    nodes: Annotated[int, Field(ge=0)]
    radius_m: PositiveFloat = Field(description="IoT nodes are placed uniformly in this disk")
    traffic: Traffic
    packet_bits: Annotated[int, Field(ge=1)] = 1024
    buffer_bits: Annotated[int, Field(ge=1)] | None = Field(None, description="overrides relays.buffer_bits")
    active_from_s: NonNegFloat = Field(0.0, description="the cluster appears at this time")

    @model_validator(mode="after")
    def _relay_or_count(self) -> Cluster:
        if self.relay is not None and self.count > 1:
            raise ValueError("relay: a fixed relay cell cannot be combined with count > 1")
        return self


class Relays(Strict):
    buffer_bits: Annotated[int, Field(ge=1)]


class Link(Strict):
    rate_bps: PositiveFloat = Field(description="relay -> mobile node link rate")
    range_cells: NonNegFloat = Field(1.0, description="collection range, Euclidean, in cells")


class Radio(Strict):
    """First-order radio model (Heinzelman, Chandrakasan, Balakrishnan, HICSS 2000)."""

    e_elec_j_per_bit: NonNegFloat = 50e-9
    eps_amp_j_per_bit_m2: NonNegFloat = 100e-12


class UAV(Strict):
    """Rotary-wing propulsion power (Zeng, Xu, Zhang, IEEE TWC 18(4), 2019, eq. 12 and Table I)."""

    type: Literal["uav"]
    speed_mps: PositiveFloat = 10.0
    altitude_m: NonNegFloat = 50.0
    p0_w: NonNegFloat = 79.86  # blade profile power in hover
    pi_w: NonNegFloat = 88.63  # induced power in hover
    u_tip_mps: PositiveFloat = 120.0  # rotor blade tip speed
    v0_mps: PositiveFloat = 4.03  # mean rotor induced velocity in hover
    d0: NonNegFloat = 0.6  # fuselage drag ratio
    rho_kg_m3: PositiveFloat = 1.225  # air density
    solidity: NonNegFloat = 0.05  # rotor solidity s
    rotor_area_m2: PositiveFloat = 0.503  # rotor disc area A
    park_w: NonNegFloat = 5.0  # landed on a safe spot's pad: flight controller and radio only

    def power_w(self, v: float) -> float:
        blade = self.p0_w * (1 + 3 * v * v / self.u_tip_mps**2)
        v0 = self.v0_mps
        induced = self.pi_w * math.sqrt(math.sqrt(1 + v**4 / (4 * v0**4)) - v * v / (2 * v0 * v0))
        parasite = 0.5 * self.d0 * self.rho_kg_m3 * self.solidity * self.rotor_area_m2 * v**3
        return blade + induced + parasite


class UGV(Strict):
    """Ground robot: traction energy per metre plus constant electronics power.

    Default traction after Mei, Lu, Hu, Lee, "A case study of mobile robot's energy consumption
    and conservation techniques" (ICAR 2005): Pioneer 3DX motion power 0.29 + 7.4 v W, i.e.
    about 8 J/m at 0.5 m/s. The electronics (controller and radio) power is our assumption.
    """

    type: Literal["ugv"]
    speed_mps: PositiveFloat = 0.5
    altitude_m: NonNegFloat = 0.0
    move_j_per_m: NonNegFloat = 8.0
    idle_w: NonNegFloat = 5.0


Platform = Annotated[Union[UAV, UGV], Field(discriminator="type")]


class Mobile(Strict):
    platform: Platform
    battery_j: PositiveFloat
    start: Cell = [0, 0]
    recharge_power_w: PositiveFloat
    recharge_below: Annotated[float, Field(gt=0, le=1)] = Field(
        1.0, description="ending a slot on a safe spot below this battery fraction recharges to full"
    )
    rx_j_per_bit: NonNegFloat = Field(50e-9, description="mobile-node receive energy per bit")


class Migration(Strict):
    rate_per_node_per_h: NonNegFloat = 0.0


class Reward(Strict):
    """The paper's threshold reward (DESIGN.md section 1)."""

    data_threshold_bits: NonNegFloat
    energy_threshold_j: NonNegFloat
    r_ed: float = 1.0
    r_sd: float = 0.5
    r_ee: float = 0.0
    r_ne: float = -0.5
    r_move: float = -0.1
    r_finish: float = -100.0


class Scenario(Strict):
    name: str
    description: str = ""
    seed: Annotated[int, Field(ge=0)] = 0
    horizon_s: PositiveFloat
    grid: Grid
    clusters: Annotated[list[Cluster], Field(min_length=1)]
    relays: Relays
    link: Link
    radio: Radio = Radio()
    mobile: Mobile
    safe_spots: Annotated[list[Cell], Field(min_length=1)]
    moves: Annotated[list[MoveName], Field(min_length=4)] = [Move.north, Move.east, Move.south, Move.west]
    migration: Migration = Migration()
    reward: Reward

    @model_validator(mode="after")
    def _consistent(self) -> Scenario:
        m = self.grid.size

        def check(cell: list[int], where: str) -> None:
            if cell[0] >= m or cell[1] >= m:
                raise ValueError(f"{where}: cell {cell} is outside the {m}x{m} grid")

        check(self.mobile.start, "mobile.start")
        for i, spot in enumerate(self.safe_spots):
            check(spot, f"safe_spots[{i}]")
        for i, c in enumerate(self.clusters):
            if c.relay is not None:
                check(c.relay, f"clusters[{i}].relay")
        paper = {Move.north, Move.east, Move.south, Move.west}
        if not paper <= set(self.moves):
            raise ValueError("moves: must include north, east, south and west")
        if len(set(self.moves)) != len(self.moves):
            raise ValueError("moves: duplicates")
        if not any(c.active_from_s == 0 for c in self.clusters):
            raise ValueError("clusters: at least one cluster must be active from time 0")
        if self.relay_count > m * m:
            raise ValueError(f"clusters: {self.relay_count} relays do not fit on the grid")
        return self

    @property
    def relay_count(self) -> int:
        return sum(c.count for c in self.clusters)

    @property
    def slot_s(self) -> float:
        return self.grid.cell_m / self.mobile.platform.speed_mps

    def with_seed(self, seed: int) -> Scenario:
        return self.model_copy(update={"seed": seed})


# --- loading with errors a person can act on -----------------------------------------------------


class ScenarioError(ValueError):
    """A scenario could not be loaded; the message names the file, the field and the problem."""


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads 2e6 / 1E-9 as floats (YAML 1.1 requires a dot)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)


_LEADING_FIELD = re.compile(r"^([A-Za-z_][\w\[\]\.]*): (.*)$", re.S)
_UNION_FIELDS = {"traffic", "platform"}  # discriminated unions: pydantic puts the tag in the path


def field_path(loc: tuple) -> str:
    parts: list[str] = []
    for i, p in enumerate(loc):
        if i > 0 and loc[i - 1] in _UNION_FIELDS and isinstance(p, str):
            continue  # drop the union tag ("constant", "uav"): it is the value the user wrote
        parts.append(f"[{p}]" if isinstance(p, int) else str(p))
    return ".".join(parts).replace(".[", "[")


def format_validation_error(source: str, err: ValidationError) -> str:
    lines = []
    for e in err.errors():
        path = field_path(tuple(e["loc"]))
        got = e.get("input")
        shown = "" if isinstance(got, (dict, list)) or got is None else f" (got {got!r})"
        msg = e["msg"].removeprefix("Value error, ")
        inner = _LEADING_FIELD.match(msg)
        if inner:  # a model-level check names the field itself: fold it into the path
            path = ".".join(p for p in (path, inner.group(1)) if p)
            msg = inner.group(2)
        lines.append(f"  {path or '<top level>'}: {msg}{shown}")
    return f"{source}: invalid scenario, {len(lines)} problem(s):\n" + "\n".join(lines)


def parse_scenario(data: object, source: str = "<scenario>") -> Scenario:
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: a scenario must be a mapping of fields, got {type(data).__name__}")
    try:
        return Scenario.model_validate(data)
    except ValidationError as err:
        raise ScenarioError(format_validation_error(source, err)) from None


def load_scenario(path: str | Path) -> Scenario:
    p = Path(path)
    if not p.is_file():
        raise ScenarioError(f"{p}: no such scenario file")
    try:
        data = yaml.load(p.read_text(encoding="utf-8"), Loader=_Loader)
    except yaml.YAMLError as err:
        raise ScenarioError(f"{p}: not valid YAML: {err}") from None
    except UnicodeDecodeError:
        raise ScenarioError(f"{p}: not a UTF-8 text file") from None
    return parse_scenario(data, str(p))
