"""Request and response bodies of the planner service.

The observation in a request *is* ``simulator.observation.Observation`` (the model our simulator
builds), so an external simulator sends exactly what our own sends.
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field

from simulator.moves import MoveName
from simulator.observation import Cell, Observation

PlannerName = Annotated[str, Field(min_length=1, max_length=100, examples=["greedy"])]
Seed = Annotated[
    int | None,
    Field(
        None,
        ge=0,
        le=2**63 - 1,
        description="the episode's seed, for planners that draw random numbers (random); others ignore it",
    ),
]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class NextMoveRequest(_Strict):
    planner: PlannerName
    observation: Observation
    seed: Seed = None


class NextMovesRequest(_Strict):
    planner: PlannerName
    observations: Annotated[list[Observation], Field(min_length=1, fail_fast=True)]  # the first wrong one only
    seed: Seed = None


class SessionRequest(_Strict):
    planner: PlannerName
    seed: Seed = None


class SessionStepRequest(_Strict):
    step: Annotated[int, Field(ge=0, le=2**63 - 1, description="0 for the first move, then 1, 2, ...; "
                                                                "repeat a step to get the same answer again")]
    observation: Observation


class DecisionOut(_Strict):
    move: MoveName
    target: Cell | None = Field(None, description="the cell the planner heads to, when it has one")
    target_kind: str | None = Field(None, description="'relay', 'safe_spot' or null")


class NextMoveResponse(DecisionOut):
    planner: str
    model_version: str | None


class NextMovesResponse(_Strict):
    planner: str
    model_version: str | None
    decisions: list[DecisionOut]


class SessionStepResponse(NextMoveResponse):
    session: str
    step: int


class SessionInfo(_Strict):
    session: str
    secret: str = Field(description="the owner secret: send it as header X-Session-Secret to step or close the "
                                    "session (returned only here)")
    planner: str
    model_version: str | None
    seed: int | None
    ttl_s: float = Field(description="the session closes after this long without a request")


class EndGameLimits(_Strict):
    window_slots: int = Field(ge=1, description="an observation within this many slots of its horizon is in the end "
                                                "game when it carries recharge_power_w and energy_used_j ...")
    max_relays: int = Field(ge=0, description="... and has at most this many relays")
    max_observations: int = Field(ge=1, description="most such observations in one request")


class PlannerInfo(_Strict):
    name: str
    description: str
    learned: bool
    model_version: str | None
    allowed_moves: list[str]
    episodic: bool = Field(description="keeps memory within an episode (or takes its seed): use a session "
                                       "for in-process behaviour; stateless requests get a fresh planner")
    available: bool
    error: str | None = Field(None, description="why the planner is unavailable (its requests get 503)")
    max_batch: int = Field(ge=1, description="most observations in one /v1/next-moves request for this planner")
    max_points: int = Field(ge=1, description="most relays plus safe spots, summed over the observations of one "
                                              "request, for this planner")
    end_game: EndGameLimits | None = Field(None, description="the planner's end game by rollouts and how many "
                                                           "observations in it one request may hold; null: it has none")


class PlannersResponse(_Strict):
    planners: list[PlannerInfo]


class Health(_Strict):
    status: str


class Readiness(_Strict):
    status: str = Field(description="'ready', or 'degraded' when some planner failed to load")
    planners: dict[str, str] = Field(description="planner name -> 'ready' or 'unready'; with the API key, "
                                                 "'unavailable: <reason>' instead of 'unready'")
    dqn_model_version: str | None


class ValidationIssue(BaseModel):
    loc: list[str | int]
    msg: str
    type: str


class ErrorResponse(BaseModel):
    detail: str | list[ValidationIssue]


RETRY_AFTER = {"Retry-After": {"description": "seconds to wait before trying again", "schema": {"type": "string"}}}

ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    400: {"model": ErrorResponse, "description": "malformed request (e.g. an invalid Content-Length)"},
    401: {"model": ErrorResponse, "description": "API key missing or wrong"},
    403: {"model": ErrorResponse, "description": "session secret missing or wrong"},
    404: {"model": ErrorResponse, "description": "unknown planner or session"},
    408: {"model": ErrorResponse, "description": "the request body did not arrive in time"},
    409: {"model": ErrorResponse, "description": "session step out of order"},
    413: {"model": ErrorResponse, "description": "request body too large"},
    415: {"model": ErrorResponse, "description": "the body is not application/json"},
    422: {"model": ErrorResponse, "description": "malformed or inconsistent observation, or over a work limit of "
                                                 "this service (names the field)"},
    429: {"model": ErrorResponse, "description": "too many open sessions (in all, or of this client)",
          "headers": RETRY_AFTER},
    503: {"model": ErrorResponse, "description": "this planner failed to load (the others keep working), or the "
                                                 "worker is at its connection limit"},
}
