"""The planner service: ``uvicorn service.app:app``.

External simulators POST what their mobile node sees (``simulator.observation.Observation``) and
get the next move. Every planner in the registry is built once per worker at start-up and reused;
requests are stateless, so the service scales by adding workers. See docs/service.md.

The decision endpoints (service.handlers) read the raw body and validate it with pydantic's JSON
parser in one pass (no ``json.loads`` + re-validation) and answer with orjson; POST /v1/next-move
and /v1/next-moves are answered by the ASGI guard in front of FastAPI (service.guard), the FastAPI
routes of the same paths call the same handlers and document them. Their OpenAPI request bodies
are the same pydantic models.
"""

from __future__ import annotations

import gc
import logging
import sys
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.openapi.utils import get_openapi
from pydantic.json_schema import models_json_schema
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.responses import Response

from service.errors import error_response, json_response
from service.guard import Guard
from service.handlers import Service
from service.metrics import CONTENT_TYPE
from service.schemas import (
    ERROR_RESPONSES,
    Health,
    NextMoveRequest,
    NextMoveResponse,
    NextMovesRequest,
    NextMovesResponse,
    PlannersResponse,
    Readiness,
    SessionInfo,
    SessionRequest,
    SessionStepRequest,
    SessionStepResponse,
)
from service.settings import BadSetting, ServiceSettings, get_settings

log = logging.getLogger("collector_sim.service")

API_VERSION = "1.0.0"
REQUEST_MODELS = (NextMoveRequest, NextMovesRequest, SessionRequest, SessionStepRequest)


def _body_schema(model) -> dict:
    return {
        "requestBody": {
            "required": True,
            "content": {"application/json": {"schema": {"$ref": f"#/components/schemas/{model.__name__}"}}},
        }
    }


def create_app(settings: ServiceSettings | None = None) -> FastAPI:
    settings = settings or get_settings()
    service = Service(settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        service.start()
        # The planners and their imports are long-lived: move them out of the collector's way, so
        # full collections (latency spikes) only scan what requests allocate.
        gc.collect()
        gc.freeze()
        log.info("planners ready: %s", ", ".join(service.pool.ready()) or "none")
        yield

    app = FastAPI(
        title="collector-sim planner service",
        version=API_VERSION,
        description="Next move for a mobile data collector in a cluster-based IoT network. "
        "The request's observation is the simulator's Observation model.",
        lifespan=lifespan,
    )
    app.state.service = service

    @app.get("/healthz", response_model=Health, tags=["health"])
    async def healthz() -> Response:
        """Alive (the process answers)."""
        return json_response({"status": "ok"})

    @app.get("/readyz", response_model=Readiness, tags=["health"], responses={503: ERROR_RESPONSES[503]})
    async def readyz() -> Response:
        """Planners loaded; 'degraded' when some failed (they answer 503, the others work)."""
        if service.pool is None:
            return error_response(503, "starting: planners not loaded yet")
        states = {
            n: "ready" if e.planner is not None else f"unavailable: {e.error}" for n, e in service.pool.entries.items()
        }
        if not service.pool.ready():
            return error_response(503, "no planner could be loaded")
        dqn = service.pool.entries.get("dqn")
        return json_response({
            "status": "ready" if all(v == "ready" for v in states.values()) else "degraded",
            "planners": states,
            "dqn_model_version": dqn.model_version if dqn is not None else None,
        })

    @app.get("/v1/planners", response_model=PlannersResponse, tags=["planners"],
             responses={401: ERROR_RESPONSES[401]})
    async def list_planners() -> Response:
        """Every planner this worker serves: description, learned or not, model version, moves."""
        return json_response({"planners": [e.info() for e in service.pool.entries.values()]})

    decide_errors = {k: ERROR_RESPONSES[k] for k in (401, 404, 413, 422, 503)}

    @app.post("/v1/next-move", response_model=NextMoveResponse, tags=["planners"], responses=decide_errors,
              openapi_extra=_body_schema(NextMoveRequest))
    async def next_move(request: Request) -> Response:
        """The next move for one observation (body: planner name + Observation)."""
        return handle_next_move(await request.body())

    @app.post("/v1/next-moves", response_model=NextMovesResponse, tags=["planners"], responses=decide_errors,
              openapi_extra=_body_schema(NextMovesRequest))
    async def next_moves(request: Request) -> Response:
        """The next moves for a batch of observations (many nodes or simulations); the DQN answers
        the whole batch in one forward pass."""
        return handle_next_moves(await request.body())

    handle_open_session = service.endpoint("sessions", service.open_session)

    @app.post("/v1/sessions", status_code=201, response_model=SessionInfo, tags=["sessions"],
              responses={k: ERROR_RESPONSES[k] for k in (401, 404, 413, 422, 429, 503)},
              openapi_extra=_body_schema(SessionRequest))
    async def open_session(request: Request) -> Response:
        """Open an episode for a planner that keeps memory between moves (``episodic`` in
        /v1/planners); stateless planners work in sessions too."""
        return handle_open_session(await request.body())

    step_handler = service.endpoint("session-next-move", lambda pair: service.session_step(*pair))

    @app.post("/v1/sessions/{session_id}/next-move", response_model=SessionStepResponse, tags=["sessions"],
              responses={k: ERROR_RESPONSES[k] for k in (401, 404, 409, 413, 422, 503)},
              openapi_extra=_body_schema(SessionStepRequest))
    async def session_next_move(session_id: str, request: Request) -> Response:
        """The next move of the session's episode; repeating a step returns the same answer."""
        return step_handler((session_id, await request.body()))

    @app.delete("/v1/sessions/{session_id}", status_code=204, response_class=Response, tags=["sessions"],
                responses={401: ERROR_RESPONSES[401], 404: ERROR_RESPONSES[404]})
    async def close_session(session_id: str) -> Response:
        """Close a session (idle sessions also expire)."""
        return service.close_session(session_id)

    @app.get("/metrics", tags=["health"], response_class=Response,
             responses={200: {"content": {"text/plain": {"schema": {"type": "string"}}}}, 401: ERROR_RESPONSES[401]})
    async def metrics() -> Response:
        """Prometheus counters and latency histograms per planner (this worker)."""
        return Response(service.metrics.exposition(), media_type=CONTENT_TYPE)

    @app.exception_handler(RequestValidationError)
    async def on_request_validation(request: Request, exc: RequestValidationError) -> Response:
        return error_response(422, [
            {"loc": list(e.get("loc", ())), "msg": str(e.get("msg", "")), "type": str(e.get("type", ""))}
            for e in exc.errors()
        ])

    @app.exception_handler(StarletteHTTPException)
    async def on_http_error(request: Request, exc: StarletteHTTPException) -> Response:
        return error_response(exc.status_code, str(exc.detail))

    @app.exception_handler(Exception)
    async def on_unexpected(request: Request, exc: Exception) -> Response:
        # Last resort: never a 500. Planner failures are caught per request above.
        log.exception("unexpected error on %s", request.url.path)
        return error_response(503, f"the service could not answer: {type(exc).__name__}: {exc}")

    def openapi() -> dict:
        if app.openapi_schema is None:
            schema = get_openapi(title=app.title, version=app.version, description=app.description,
                                 routes=app.routes)
            _, defs = models_json_schema(
                [(m, "validation") for m in REQUEST_MODELS], ref_template="#/components/schemas/{model}"
            )
            schema.setdefault("components", {}).setdefault("schemas", {}).update(defs.get("$defs", {}))
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi

    handle_next_move = service.endpoint("next-move", service.next_move)
    handle_next_moves = service.endpoint("next-moves", service.next_moves)
    fast = {("POST", "/v1/next-move"): handle_next_move, ("POST", "/v1/next-moves"): handle_next_moves}
    app.add_middleware(Guard, api_key=settings.api_key, max_body_bytes=settings.max_body_bytes, fast=fast,
                       on_reject=service.metrics.reject)
    if settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins, allow_methods=["GET", "POST"],
                           allow_headers=["Content-Type", "X-API-Key", "Authorization"])
    return app


try:
    app = create_app()
except BadSetting as e:  # uvicorn would print a traceback; one line naming the variable is clearer
    sys.exit(f"collector-sim service: bad setting: {e}")
