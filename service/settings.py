"""Service settings, read from environment variables (prefix ``COLLECTOR_SIM_``).

Checkpoints are loaded only from paths given here, never from a request.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from pydantic import Field, ValidationError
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
    max_body_bytes: int = Field(4_194_304, gt=0, description="larger request bodies get 413")
    max_batch: int = Field(4096, gt=0, description="most observations in one /v1/next-moves request")
    cors_origins: list[str] = Field(
        default_factory=list, description='JSON list of allowed origins; empty (default): CORS off'
    )
    max_range_cells: float = Field(
        20.0, gt=0, description="observations with a larger range_cells get 422 (planner geometry grows "
        "with the square of the range or faster: a guard against requests that would stall a worker)"
    )
    max_sessions: int = Field(1024, gt=0, description="most open sessions per worker (more: 429)")
    session_ttl_s: float = Field(600.0, gt=0, description="a session idle this long is closed")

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
