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
import warnings
from contextlib import asynccontextmanager

from fastapi import FastAPI, Header, Path, Request
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.openapi.utils import get_openapi
from pydantic.json_schema import models_json_schema
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.responses import Response

from service.errors import error_response, json_response
from service.guard import Guard, key_matches
from service.handlers import SECRET_COOKIE, Service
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
from service.openapi_limits import document_limits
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
        docs_url="/docs" if settings.docs else None,
        redoc_url=None,
    )
    app.state.service = service

    api_key = settings.api_key.encode() if settings.api_key else None
    health = dict(methods=["GET", "HEAD"], tags=["health"])

    @app.api_route("/healthz", response_model=Health, **health)
    @app.api_route("/v2/health/live", response_model=Health, **health)
    async def healthz() -> Response:
        """Alive (the process answers); /v2/health/live is the KServe v2 name."""
        return json_response({"status": "ok"})

    @app.api_route("/readyz", response_model=Readiness, responses={503: ERROR_RESPONSES[503]}, **health)
    @app.api_route("/v2/health/ready", response_model=Readiness, responses={503: ERROR_RESPONSES[503]}, **health)
    async def readyz(request: Request) -> Response:
        """Planners loaded; 'degraded' when some failed (they answer 503, the others work). Why a
        planner failed is shown only to a request with the API key (and in /v1/planners)."""
        if service.pool is None:
            return error_response(503, "starting: planners not loaded yet")
        detailed = key_matches(request.scope["headers"], api_key)
        states = {
            n: "ready" if e.planner is not None else (f"unavailable: {e.error}" if detailed else "unready")
            for n, e in service.pool.entries.items()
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
        return json_response({"planners": [
            {**e.info(), "max_batch": settings.batch_limit(e.name, e.costly),
             "max_points": settings.points_limit(e.name, e.costly),
             "end_game": None if e.end_game is None else {
                 "window_slots": e.end_game.window, "max_relays": e.end_game.max_relays,
                 "max_observations": settings.max_end_game_observations}}
            for e in service.pool.entries.values()]})

    decide_errors = {k: ERROR_RESPONSES[k] for k in (400, 401, 404, 408, 413, 415, 422, 503)}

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

    handle_open_session = service.endpoint("sessions", lambda pair: service.open_session(*pair))
    secret_header = Header(None, alias="X-Session-Secret", max_length=200,
                           description="the session's owner secret (`secret` of the open-session answer; "
                           "also accepted as the cookie the answer sets)")
    session_path = Path(max_length=100, description="the session id (`session` of the open-session answer)")

    @app.post("/v1/sessions", status_code=201, response_model=SessionInfo, tags=["sessions"],
              operation_id="open_session",
              responses={k: ERROR_RESPONSES[k] for k in (400, 401, 404, 413, 415, 422, 429, 503)},
              openapi_extra=_body_schema(SessionRequest))
    async def open_session(request: Request) -> Response:
        """Open an episode for a planner that keeps memory between moves (``episodic`` in
        /v1/planners); stateless planners work in sessions too. The answer's ``secret`` is needed
        to step or close the session."""
        client = request.client.host if request.client else ""
        return handle_open_session((await request.body(), client))

    step_handler = service.endpoint("session-next-move", lambda args: service.session_step(*args))

    @app.post("/v1/sessions/{session_id}/next-move", response_model=SessionStepResponse, tags=["sessions"],
              operation_id="session_next_move",
              responses={k: ERROR_RESPONSES[k] for k in (400, 401, 403, 404, 409, 413, 415, 422, 503)},
              openapi_extra=_body_schema(SessionStepRequest))
    async def session_next_move(request: Request, session_id: str = session_path,
                                x_session_secret: str | None = secret_header) -> Response:
        """The next move of the session's episode; repeating a step returns the same answer."""
        secret = x_session_secret or request.cookies.get(SECRET_COOKIE)
        return step_handler((session_id, await request.body(), secret))

    @app.delete("/v1/sessions/{session_id}", status_code=204, response_class=Response, tags=["sessions"],
                operation_id="close_session",
                responses={k: ERROR_RESPONSES[k] for k in (401, 403, 404, 422)})
    async def close_session(request: Request, session_id: str = session_path,
                            x_session_secret: str | None = secret_header) -> Response:
        """Close a session (idle sessions also expire)."""
        return service.close_session(session_id, x_session_secret or request.cookies.get(SECRET_COOKIE))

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
        response = error_response(exc.status_code, str(exc.detail))
        response.headers.update(exc.headers or {})  # 405: Allow
        return response

    @app.exception_handler(Exception)
    async def on_unexpected(request: Request, exc: Exception) -> Response:
        # Last resort: never a 500. Planner failures are caught per request above.
        log.exception("unexpected error on %s", request.url.path)
        return error_response(503, f"the service could not answer: {type(exc).__name__}: {exc}")

    def openapi() -> dict:
        if app.openapi_schema is None:
            with warnings.catch_warnings():  # GET+HEAD routes share an operation id; HEAD is dropped below
                warnings.simplefilter("ignore", UserWarning)
                schema = get_openapi(title=app.title, version=app.version, description=app.description,
                                     routes=app.routes)
            _, defs = models_json_schema(
                [(m, "validation") for m in REQUEST_MODELS], ref_template="#/components/schemas/{model}"
            )
            schema.setdefault("components", {}).setdefault("schemas", {}).update(defs.get("$defs", {}))
            app.openapi_schema = document_limits(schema, settings, service.served())
        return app.openapi_schema

    app.openapi = openapi

    handle_next_move = service.endpoint("next-move", service.next_move)
    handle_next_moves = service.endpoint("next-moves", service.next_moves)
    fast = {("POST", "/v1/next-move"): handle_next_move, ("POST", "/v1/next-moves"): handle_next_moves}
    app.add_middleware(Guard, api_key=settings.api_key, max_body_bytes=settings.max_body_bytes, fast=fast,
                       on_reject=service.metrics.reject, metrics=service.metrics,
                       fair_share=settings.fair_share)
    if settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins, allow_methods=["GET", "POST", "DELETE"],
                           allow_headers=["Content-Type", "X-API-Key", "Authorization", "X-Session-Secret"],
                           expose_headers=["Retry-After"])  # sessions: the secret header and DELETE
    return app


try:
    app = create_app()
except BadSetting as e:  # uvicorn would print a traceback; one line naming the variable is clearer
    sys.exit(f"collector-sim service: bad setting: {e}")
