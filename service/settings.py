"""Service settings, read from environment variables (prefix ``COLLECTOR_SIM_``).

Checkpoints are loaded only from paths given here, never from a request.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from pydantic import Field, ValidationError, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict, SettingsError


class ServiceSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="COLLECTOR_SIM_", extra="ignore")

    dqn_model_path: Path | None = Field(
        None, description="checkpoint for the `dqn` planner; unset: the planner's own default model"
    )
    planner_models: dict[str, Path] = Field(
        default_factory=dict,
        description='checkpoints for other learned planners, JSON: {"name": "/path/to/model"}',
    )
    planners: list[str] = Field(
        default_factory=list, description='JSON list: serve only these planners (and the extra ones); empty: all registered'
    )
    extra_planners: dict[str, str] = Field(
        default_factory=dict,
        description='planners served besides the registry\'s, JSON: {"name": "package.module:PlannerClass"}',
    )
    api_key: str | None = Field(
        None, description="when set, every /v1 and /metrics request needs header X-API-Key (or Bearer)"
    )
    max_body_bytes: int = Field(524_288, gt=0, description="larger request bodies get 413")
    max_batch: int = Field(256, gt=0, description="most observations in one /v1/next-moves request")
    costly_max_batch: int = Field(
        8, ge=1, description="most observations in one request for a costly planner: one that decides at about "
        "lookahead's cost (lookahead, lookahead-macro, and a learned planner whose model reads lookahead's choice or "
        "flies the macro switch, as the shipped dqn-target, dqn and ppo-target do: about 0.5 ms per observation "
        "against 0.01-0.05 for the others)",
    )
    planner_max_batch: dict[str, int] = Field(
        default_factory=dict,
        description='JSON {"planner": n}: batch limits by planner name, in place of max_batch or costly_max_batch',
    )
    cors_origins: list[str] = Field(
        default_factory=list, description='JSON list of allowed origins; empty (default): CORS off'
    )
    docs: bool = Field(False, description="serve /docs (Swagger UI, loaded from a CDN by the browser); off by default")
    # --- work per request (service.limits): over a limit is 422 at once, before any planner runs
    max_range_cells: float = Field(
        20.0, gt=0, description="observations with a larger range_cells get 422 (planner geometry grows "
        "with the square of the range or faster: a guard against requests that would stall a worker)"
    )
    max_grid_size: int = Field(1024, ge=2, description="largest grid_size of an observation")
    max_relays: int = Field(256, ge=0, description="most relays in one observation")
    max_safe_spots: int = Field(64, ge=1, description="most safe spots in one observation")
    max_layout_cells: int = Field(
        4096, gt=0, description="relays x cells of the collection disk (pi r^2), summed over the distinct "
        "layouts of a request: the size of the range tables a planner builds for a new layout"
    )
    costly_max_points: int = Field(
        512, ge=1, description="most relays plus safe spots in one request for a costly planner (its cost per "
        "observation grows with the relays: about 10 us per relay)",
    )
    planner_max_points: dict[str, int] = Field(
        default_factory=dict,
        description='JSON {"planner": n}: limits of relays plus safe spots per request by planner name, in place '
        "of max_request_points or costly_max_points",
    )
    max_request_points: int = Field(
        2048, gt=0, description="relays plus safe spots, summed over the observations of one request"
    )
    max_tsp_relays: int = Field(
        14, ge=0, description="most relays of an observation for the tsp planner (a new relay set is solved "
        "exactly up to 20 relays, up to 0.2 s of local search above; 14 relays: under 1 ms, 16: up to 10 ms, "
        "20: up to 0.13 s)"
    )
    max_learned_table_cells: int = Field(
        32_768, gt=0, description="grid_size^2 x (relays + 1) of an observation for a learned planner (dqn) or "
        "lookahead-macro: the size of the tables the encoder builds for a new layout (a million cells: about a second)"
    )
    max_request_table_cells: int = Field(
        262_144, gt=0, description="grid_size^2 x (relays + 1) summed over the distinct encoder layouts of one "
        "request for a learned planner or lookahead-macro (8 x max_learned_table_cells: about 50 ms of tables)"
    )
    max_end_game_observations: int = Field(
        2, ge=1, description="most observations in one request that a planner plays by its end game's rollouts "
        "(dqn-target, lookahead-end-game: those in their last 100 slots with recharge_power_w and energy_used_j given and at most 64 "
        "relays; each costs up to 5 x 100 lookahead decisions, 0.1-0.3 s at 64 relays)"
    )
    max_tsp_tours: int = Field(2, ge=1, description="most distinct relay sets (tours to solve) in one tsp request")
    fair_share: float = Field(
        0.25, gt=0, le=1, description="most of a worker's time one connection's expensive decisions (over 2 ms) "
        "may take: after one that took c seconds, its next waits c x (1/fair_share - 1); 1: off"
    )
    layout_cache_bytes: int = Field(
        64 * 2**20, gt=0, description="bytes of per-layout planner tables kept per worker, in each of the two "
        "caches: the static planners' geometry and the learned planners' encoder tables (least recently used "
        "layouts are dropped first)"
    )
    # --- sessions
    max_sessions: int = Field(1024, gt=0, description="most open sessions per worker (more: 429)")
    max_sessions_per_client: int = Field(64, gt=0, description="most open sessions per client address (more: 429)")
    session_ttl_s: float = Field(600.0, gt=0, description="a session idle this long is closed")
    # --- connections (service.server: python -m service)
    max_connections: int = Field(
        1000, gt=0, description="open connections per worker; more are answered 503 and closed"
    )
    keep_alive_s: float = Field(5.0, gt=0, description="an idle kept-alive connection is closed after this long")
    header_timeout_s: float = Field(5.0, gt=0, description="a request's headers must arrive within this time (408)")
    body_timeout_s: float = Field(10.0, gt=0, description="a request's body must arrive within this time (408)")

    @field_validator("api_key")
    @classmethod
    def _key_not_empty(cls, v: str | None) -> str | None:
        if v is not None and not v.strip():
            raise ValueError("is empty: unset it to serve without authentication, or set a key")
        return v

    @field_validator("planner_max_batch", "planner_max_points")
    @classmethod
    def _positive_limits(cls, v: dict[str, int]) -> dict[str, int]:
        bad = {name: n for name, n in v.items() if n < 1}
        if bad:
            raise ValueError(f"every limit must be at least 1, got {bad}")
        return v

    def batch_limit(self, planner: str, costly: bool = False) -> int:
        """Most observations in one /v1/next-moves request for ``planner`` (``costly``: Planner.costly)."""
        default = self.costly_max_batch if costly else self.max_batch
        return min(self.max_batch, self.planner_max_batch.get(planner, default))

    def points_limit(self, planner: str, costly: bool = False) -> int:
        """Most relays plus safe spots, summed over the observations of one request, for ``planner``."""
        default = self.costly_max_points if costly else self.max_request_points
        return min(self.max_request_points, self.planner_max_points.get(planner, default))

    def model_path_for(self, planner: str) -> Path | None:
        if planner == "dqn" and self.dqn_model_path is not None:
            return self.dqn_model_path
        return self.planner_models.get(planner)


class BadSetting(ValueError):
    """An environment variable the service cannot use; the message names it."""


@lru_cache(maxsize=1)
def get_settings() -> ServiceSettings:
    try:
        return ServiceSettings()
    except ValidationError as e:
        problems = "; ".join(
            f"COLLECTOR_SIM_{'_'.join(str(p) for p in err['loc'][:1]).upper()}: {err['msg']}" for err in e.errors()
        )
        raise BadSetting(problems) from None
    except SettingsError as e:
        raise BadSetting(f"{e} (COLLECTOR_SIM_* variables of dict and list settings are JSON)") from None
