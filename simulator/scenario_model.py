"""The Scenario contract: one validated description of a world (pydantic models).

Every model is strict and rejects unknown keys, so a typo in a scenario file is an error that
names the field instead of a silently ignored setting. Every number is finite and bounded
(``simulator.scenario_limits``, docs/model.md "Limits").
"""

from __future__ import annotations

import math
from typing import Annotated, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError, model_validator

from simulator import scenario_limits as L
from simulator.moves import Move, MoveName


class ScenarioError(ValueError):
    """A scenario could not be loaded; the message names the file, the field and the problem."""


def Num(lo: float | None = None, hi: float | None = None, *, gt: float | None = None, **kw):
    """A finite float within bounds (``ge=lo``, ``le=hi``, or ``gt``)."""
    return Annotated[float, Field(ge=lo, gt=gt, le=hi, **kw)]


def Int(lo: int, hi: int, **kw):
    return Annotated[int, Field(ge=lo, le=hi, **kw)]


Cell = Annotated[list[Int(0, L.MAX_GRID - 1)], Field(min_length=2, max_length=2)]
Seconds = Num(0, L.MAX_TIME_S)
Period = Num(gt=0, hi=L.MAX_TIME_S)
Rate = Num(0, L.MAX_RATE)
Power = Num(0, L.MAX_POWER_W)
Seed = Int(0, L.MAX_SEED)
SEED = TypeAdapter(Seed)


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)


class Grid(Strict):
    size: Annotated[int, Field(ge=2, le=L.MAX_GRID, description="M: the grid has M x M cells")]
    cell_m: Num(L.MIN_CELL_M, L.MAX_CELL_M) = Field(description="X: side of one cell in metres")


# --- traffic profiles: per-node packet rate (packets/s) as a function of time ----------------


class ConstantTraffic(Strict):
    profile: Literal["constant"]
    rate: Rate = Field(description="packets per second per node")


class DiurnalTraffic(Strict):
    """rate(t) = mean_rate * (1 + amplitude * cos(2 pi (t - peak) / period))."""

    profile: Literal["diurnal"]
    mean_rate: Rate
    amplitude: Num(0, 1) = 0.8
    peak_hour: Union[Annotated[float, Field(ge=0, lt=24)], Literal["random"]] = 12.0
    period_s: Period = 86400.0


class BurstyTraffic(Strict):
    """Two-state (off/on) Markov-modulated rate; state durations are exponential."""

    profile: Literal["bursty"]
    base_rate: Rate
    burst_rate: Rate
    mean_on_s: Num(L.MIN_ON_OFF_S, L.MAX_TIME_S)
    mean_off_s: Num(L.MIN_ON_OFF_S, L.MAX_TIME_S)


class PiecewiseTraffic(Strict):
    """A table of [time_s, rate] points; the rate holds (step) or is interpolated (linear)."""

    profile: Literal["piecewise"]
    points: Annotated[
        list[Annotated[list[Num(0, L.MAX_TIME_S)], Field(min_length=2, max_length=2)]],
        Field(min_length=1, max_length=L.MAX_TABLE_POINTS),
    ]
    interpolation: Literal["step", "linear"] = "step"
    period_s: Period | None = None

    @model_validator(mode="after")
    def _times_increasing(self) -> PiecewiseTraffic:
        times = [p[0] for p in self.points]
        if any(b <= a for a, b in zip(times, times[1:])):
            raise ValueError("points: times must be strictly increasing")
        if times[0] != 0:
            raise ValueError("points: the first point must be at time 0")
        # the table repeats every period_s: a later point is never used; one at period_s is, by linear
        # interpolation only (it closes the last segment)
        period, step = self.period_s, self.interpolation == "step"
        unused = [] if period is None else [i for i, t in enumerate(times) if (t >= period if step else t > period)]
        if unused:
            i, where = unused[0], "before" if step else "at or before"
            raise ValueError(f"points[{i}]: time {times[i]:g} s is not {where} period_s ({self.period_s:g} s) with "
                             f"{self.interpolation} interpolation; the table repeats every period_s, so that point "
                             "would never be used")
        for i, (_, r) in enumerate(self.points):
            if r > L.MAX_RATE:
                raise ValueError(f"points[{i}]: rate {r:g} is over the limit of {L.MAX_RATE:g} packets/s per node")
        return self


Traffic = Annotated[
    Union[ConstantTraffic, DiurnalTraffic, BurstyTraffic, PiecewiseTraffic],
    Field(discriminator="profile"),
]


class Cluster(Strict):
    relay: Cell | None = Field(None, description="relay cell [x, y]; drawn from the seed if absent")
    count: Int(1, L.MAX_RELAYS) = Field(1, description="replicate this cluster (random relays)")
    nodes: Int(0, L.MAX_NODES_PER_CLUSTER)
    radius_m: Num(gt=0, hi=L.MAX_RADIUS_M) = Field(description="IoT nodes are placed uniformly in this disk")
    traffic: Traffic
    packet_bits: Int(1, L.MAX_PACKET_BITS) = 1024
    buffer_bits: Int(1, L.MAX_BUFFER_BITS) | None = Field(None, description="overrides relays.buffer_bits")
    active_from_s: Seconds = Field(0.0, description="the cluster appears at this time")

    @model_validator(mode="after")
    def _relay_or_count(self) -> Cluster:
        if self.relay is not None and self.count > 1:
            raise ValueError("relay: a fixed relay cell cannot be combined with count > 1")
        return self


class Relays(Strict):
    buffer_bits: Int(1, L.MAX_BUFFER_BITS)


class Link(Strict):
    rate_bps: Num(gt=0, hi=L.MAX_LINK_BPS) = Field(description="relay -> mobile node link rate")
    range_cells: Num(0, L.MAX_RANGE_CELLS) = Field(1.0, description="collection range, Euclidean, in cells")


class Radio(Strict):
    """First-order radio model (Heinzelman, Chandrakasan, Balakrishnan, HICSS 2000)."""

    e_elec_j_per_bit: Num(0, L.MAX_J_PER_BIT) = 50e-9
    eps_amp_j_per_bit_m2: Num(0, L.MAX_J_PER_BIT_M2) = 100e-12


Speed = Num(L.MIN_SPEED_MPS, L.MAX_SPEED_MPS)
Altitude = Num(0, L.MAX_ALTITUDE_M)


class UAV(Strict):
    """Rotary-wing propulsion power (Zeng, Xu, Zhang, IEEE TWC 18(4), 2019, eq. 12 and Table I)."""

    type: Literal["uav"]
    speed_mps: Speed = 10.0
    altitude_m: Altitude = 50.0
    p0_w: Power = 79.86  # blade profile power in hover
    pi_w: Power = 88.63  # induced power in hover
    u_tip_mps: Num(1, L.MAX_ROTOR_SPEED_MPS) = 120.0  # rotor blade tip speed
    v0_mps: Num(0.01, L.MAX_SPEED_MPS) = 4.03  # mean rotor induced velocity in hover
    d0: Num(0, L.MAX_UAV_RATIO) = 0.6  # fuselage drag ratio
    rho_kg_m3: Num(gt=0, hi=L.MAX_AIR_DENSITY) = 1.225  # air density
    solidity: Num(0, 1) = 0.05  # rotor solidity s
    rotor_area_m2: Num(gt=0, hi=L.MAX_ROTOR_AREA_M2) = 0.503  # rotor disc area A
    park_w: Power = 5.0  # landed on a safe spot's pad: flight controller and radio only

    def power_w(self, v: float) -> float:
        blade = self.p0_w * (1 + 3 * v * v / self.u_tip_mps**2)
        v0 = self.v0_mps
        # max(0, .): the difference is >= 0 exactly, but rounding at extreme speeds must not make it negative
        induced = self.pi_w * math.sqrt(max(0.0, math.sqrt(1 + v**4 / (4 * v0**4)) - v * v / (2 * v0 * v0)))
        parasite = 0.5 * self.d0 * self.rho_kg_m3 * self.solidity * self.rotor_area_m2 * v**3
        return blade + induced + parasite

    def move_energy_j(self, cell_m: float, slot_s: float) -> float:
        """One slot crossing one cell."""
        return self.power_w(self.speed_mps) * slot_s


class UGV(Strict):
    """Ground robot: traction energy per metre plus constant electronics power.

    Default traction after Mei, Lu, Hu, Lee, "A case study of mobile robot's energy consumption
    and conservation techniques" (ICAR 2005): Pioneer 3DX motion power 0.29 + 7.4 v W, i.e.
    about 8 J/m at 0.5 m/s. The electronics (controller and radio) power is our assumption.
    """

    type: Literal["ugv"]
    speed_mps: Speed = 0.5
    altitude_m: Altitude = 0.0
    move_j_per_m: Num(0, L.MAX_J_PER_M) = 8.0
    idle_w: Power = 5.0

    def move_energy_j(self, cell_m: float, slot_s: float) -> float:
        """One slot crossing one cell."""
        return self.move_j_per_m * cell_m + self.idle_w * slot_s


Platform = Annotated[Union[UAV, UGV], Field(discriminator="type")]


class Mobile(Strict):
    platform: Platform
    battery_j: Num(gt=0, hi=L.MAX_BATTERY_J)
    start: Cell = [0, 0]
    recharge_power_w: Num(L.MIN_RECHARGE_W, L.MAX_POWER_W)
    recharge_below: Annotated[float, Field(gt=0, le=1)] = Field(
        1.0, description="ending a slot on a safe spot below this battery fraction recharges to full"
    )
    rx_j_per_bit: Num(0, L.MAX_J_PER_BIT) = Field(50e-9, description="mobile-node receive energy per bit")


class Migration(Strict):
    rate_per_node_per_h: Num(0, L.MAX_MIGRATION_PER_H) = 0.0


Reward_ = Num(-L.MAX_REWARD, L.MAX_REWARD)


class Reward(Strict):
    """The paper's threshold reward (DESIGN.md section 1)."""

    data_threshold_bits: Num(0, L.MAX_THRESHOLD)
    energy_threshold_j: Num(0, L.MAX_THRESHOLD)
    r_ed: Reward_ = 1.0
    r_sd: Reward_ = 0.5
    r_ee: Reward_ = 0.0
    r_ne: Reward_ = -0.5
    r_move: Reward_ = -0.1
    r_finish: Reward_ = -100.0


class Scenario(Strict):
    name: Annotated[str, Field(pattern=L.NAME_PATTERN, description="letters, digits, '.', '_', '-' (at most 64; a run folder is named after it)")]
    description: Annotated[str, Field(max_length=L.MAX_DESCRIPTION_CHARS)] = ""
    seed: Seed = 0
    horizon_s: Period
    grid: Grid
    clusters: Annotated[list[Cluster], Field(min_length=1, max_length=L.MAX_CLUSTER_ENTRIES)]
    relays: Relays
    link: Link
    radio: Radio = Radio()
    mobile: Mobile
    safe_spots: Annotated[list[Cell], Field(min_length=1, max_length=L.MAX_SAFE_SPOTS)]
    moves: Annotated[list[MoveName], Field(min_length=4, max_length=len(Move))] = [Move.north, Move.east, Move.south, Move.west]
    migration: Migration = Migration()
    reward: Reward

    @model_validator(mode="after")
    def _consistent(self) -> Scenario:
        m = self.grid.size

        def check(cell: list[int], where: str) -> None:
            if cell[0] >= m or cell[1] >= m:
                raise ValueError(f"{where}: cell {cell} is outside the {m}x{m} grid")

        check(self.mobile.start, "mobile.start")
        spots: dict[tuple[int, int], int] = {}
        for i, spot in enumerate(self.safe_spots):
            check(spot, f"safe_spots[{i}]")
            if tuple(spot) in spots:
                raise ValueError(f"safe_spots[{i}]: cell {spot} is already safe_spots[{spots[tuple(spot)]}]")
            spots[tuple(spot)] = i
        fixed: dict[tuple[int, int], int] = {}
        for i, c in enumerate(self.clusters):
            if c.relay is None:
                continue
            where, cell = f"clusters[{i}].relay", tuple(c.relay)
            check(c.relay, where)
            if cell in fixed:
                raise ValueError(f"{where}: cell {c.relay} already holds the relay of clusters[{fixed[cell]}] (one relay per cell)")
            if cell in spots:
                raise ValueError(f"{where}: cell {c.relay} is safe_spots[{spots[cell]}] (relays and safe spots take distinct cells)")
            fixed[cell] = i
        paper = {Move.north, Move.east, Move.south, Move.west}
        if not paper <= set(self.moves):
            raise ValueError("moves: must include north, east, south and west")
        if len(set(self.moves)) != len(self.moves):
            raise ValueError("moves: duplicates")
        self._check_recharge_level()
        if not any(c.active_from_s == 0 for c in self.clusters):
            raise ValueError("clusters: at least one cluster must be active from time 0")
        if self.relay_count > L.MAX_RELAYS:
            raise ValueError(f"clusters: {self.relay_count} relays are over the limit of {L.MAX_RELAYS}")
        free = m * m - len(fixed) - len(spots)
        drawn = self.relay_count - len(fixed)
        if drawn > free:
            raise ValueError(f"clusters: {drawn} random relays do not fit in the {free} free cells of the {m}x{m} grid")
        return self

    def _check_recharge_level(self) -> None:
        """Without hover every slot is a move, so a node on its safe spot above the recharge level
        must be able to go out and come back, or it is stranded there (and counted as depleted)."""
        mob = self.mobile
        if Move.hover in self.moves:
            return
        level, two_moves = mob.recharge_below * mob.battery_j, 2 * mob.platform.move_energy_j(self.grid.cell_m, self.slot_s)
        if level < two_moves:  # (with recharge_below 1 the level is the battery itself)
            field = "battery_j" if mob.recharge_below >= 1 else "recharge_below"
            raise ValueError(
                f"mobile.{field}: {mob.recharge_below:g} of battery_j ({level:g} J) is less than two moves "
                f"({two_moves:g} J) and there is no hover: a node on its safe spot at that level could neither "
                "stay nor go out and back; raise battery_j or recharge_below, or allow hover")

    @property
    def relay_count(self) -> int:
        return sum(c.count for c in self.clusters)

    @property
    def slot_s(self) -> float:
        return self.grid.cell_m / self.mobile.platform.speed_mps

    def with_seed(self, seed: int) -> Scenario:
        """This scenario with another seed, validated like the file's ``seed``."""
        try:
            SEED.validate_python(seed)
        except ValidationError as err:
            raise ScenarioError(f"seed: {err.errors()[0]['msg']} (got {seed!r})") from None
        return self.model_copy(update={"seed": seed})
