"""The planner service: ``uvicorn service.app:app``.

External simulators POST what their mobile node sees (``simulator.observation.Observation``) and
get the next move. Every planner in the registry is built once per worker at start-up and reused;
requests are stateless, so the service scales by adding workers. See docs/service.md.

The two decision endpoints read the raw body and validate it with pydantic's JSON parser in one
pass (no ``json.loads`` + re-validation) and answer with orjson: the per-request overhead is close
to a bare FastAPI endpoint's. Their OpenAPI request bodies are the same pydantic models.
"""

from __future__ import annotations

import gc
import logging
from contextlib import asynccontextmanager
from time import perf_counter

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.openapi.utils import get_openapi
from pydantic import ValidationError
from pydantic.json_schema import models_json_schema
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.responses import Response

from service.errors import error_response, json_response, validation_issues, validation_response
from service.guard import Guard
from service.metrics import CONTENT_TYPE, ServiceMetrics
from service.planner_pool import PlannerNotFound, PlannerPool, PlannerUnavailable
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
from service.sessions import SessionLimit, SessionNotFound, SessionStore, StepConflict
from service.settings import ServiceSettings, get_settings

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


class PlannerError(Exception):
    """A planner raised, or answered something unusable, for a valid observation."""


def _decision_dict(decision, allowed, where: str) -> dict:
    move = getattr(decision, "move", None)
    if move is None:
        raise PlannerError(f"answered no move ({where})")
    if move not in allowed:
        raise PlannerError(f"answered {getattr(move, 'value', move)!r}, not in {where}.allowed_moves")
    return {"move": move, "target": decision.target, "target_kind": decision.target_kind}


def _range_problem(observations, limit: float, where) -> Response | None:
    for i, obs in enumerate(observations):
        if obs.range_cells > limit:
            return error_response(422, [{
                "loc": ["body", *where(i), "range_cells"],
                "msg": f"range_cells {obs.range_cells:g} is over this service's limit of {limit:g} cells",
                "type": "less_than_equal",
            }])
    return None


class Service:
    """What one worker holds: settings, the planner pool and the metrics."""

    def __init__(self, settings: ServiceSettings):
        self.settings = settings
        self.metrics = ServiceMetrics()
        self.pool: PlannerPool | None = None
        self.sessions = SessionStore(settings.max_sessions, settings.session_ttl_s)

    def start(self) -> None:
        s = self.settings
        names_with_models = {"dqn", *s.planner_models}
        paths = {n: s.model_path_for(n) for n in names_with_models if s.model_path_for(n) is not None}
        self.pool = PlannerPool(paths, s.extra_planners, s.planners).load()

    def endpoint(self, label: str, decide):
        """``body -> Response`` for one decision endpoint: timed, counted, and never raising."""
        record = self.metrics.record

        def handle(body: bytes) -> Response:
            t0 = perf_counter()
            try:
                response, planner, count = decide(body)
            except Exception as e:  # a bug of ours must still not become a 500
                log.exception("%s failed", label)
                response, planner, count = error_response(503, f"the service could not answer: {type(e).__name__}: {e}"), "(error)", 0
            record(label, planner, response.status_code, perf_counter() - t0, count)
            return response

        return handle

    def label(self, name: str) -> str:
        return name if name in self.pool.entries else "(unknown)"

    def lookup(self, name: str, seed: int | None):
        try:
            return self.pool.get(name, seed), None
        except PlannerNotFound as e:
            return None, error_response(404, str(e))
        except PlannerUnavailable as e:
            return None, error_response(503, str(e))

    def next_move(self, body: bytes) -> tuple[Response, str, int]:
        try:
            req = NextMoveRequest.model_validate_json(body)
        except ValidationError as e:
            return validation_response(e), "(invalid)", 0
        found, problem = self.lookup(req.planner, req.seed)
        if problem is not None:
            return problem, self.label(req.planner), 0
        entry, planner = found
        obs = req.observation
        problem = _range_problem((obs,), self.settings.max_range_cells, lambda i: ("observation",))
        if problem is not None:
            return problem, req.planner, 0
        try:
            out = _decision_dict(planner.decide(obs), obs.allowed_moves, "observation")
        except Exception as e:  # a planner's failure on one observation is that request's problem
            return _planner_failure(req.planner, e), req.planner, 1
        out["planner"] = req.planner
        out["model_version"] = entry.model_version
        return json_response(out), req.planner, 1

    def open_session(self, body: bytes) -> tuple[Response, str, int]:
        try:
            req = SessionRequest.model_validate_json(body)
        except ValidationError as e:
            return validation_response(e), "(invalid)", 0
        try:
            session = self.sessions.open(self.pool.entry(req.planner), req.seed)
        except PlannerNotFound as e:
            return error_response(404, str(e)), "(unknown)", 0
        except PlannerUnavailable as e:
            return error_response(503, str(e)), req.planner, 0
        except SessionLimit as e:
            return error_response(429, str(e)), req.planner, 0
        return json_response({
            "session": session.id, "planner": req.planner, "model_version": session.entry.model_version,
            "seed": req.seed, "ttl_s": self.settings.session_ttl_s,
        }, 201), req.planner, 0

    def session_step(self, session_id: str, body: bytes) -> tuple[Response, str, int]:
        try:
            req = SessionStepRequest.model_validate_json(body)
        except ValidationError as e:
            return validation_response(e), "(invalid)", 0
        try:
            session = self.sessions.get(session_id)
            repeat = self.sessions.check_step(session, req.step)
        except SessionNotFound as e:
            return error_response(404, str(e)), "(unknown)", 0
        except StepConflict as e:
            return error_response(409, str(e)), "(conflict)", 0
        name = session.entry.name
        if not repeat:
            obs = req.observation
            problem = _range_problem((obs,), self.settings.max_range_cells, lambda i: ("observation",))
            if problem is not None:
                return problem, name, 0
            try:
                out = _decision_dict(session.planner.decide(obs), obs.allowed_moves, "observation")
            except Exception as e:
                return _planner_failure(name, e), name, 1
            out.update(planner=name, model_version=session.entry.model_version, session=session.id, step=req.step)
            session.last_step, session.last_answer = req.step, out
        return json_response(session.last_answer), name, 0 if repeat else 1

    def close_session(self, session_id: str) -> Response:
        try:
            self.sessions.close(session_id)
        except SessionNotFound as e:
            return error_response(404, str(e))
        return Response(status_code=204)

    def next_moves(self, body: bytes) -> tuple[Response, str, int]:
        try:
            req = NextMovesRequest.model_validate_json(body)
        except ValidationError as e:
            return validation_response(e), "(invalid)", 0
        n = len(req.observations)
        if n > self.settings.max_batch:
            return error_response(422, [{
                "loc": ["body", "observations"],
                "msg": f"{n} observations; at most {self.settings.max_batch} per request",
                "type": "too_long",
            }]), self.label(req.planner), 0
        found, problem = self.lookup(req.planner, req.seed)
        if problem is not None:
            return problem, self.label(req.planner), 0
        entry, planner = found
        problem = _range_problem(req.observations, self.settings.max_range_cells, lambda i: ("observations", i))
        if problem is not None:
            return problem, req.planner, 0
        try:
            if entry.episodic:  # one planner per observation: no memory leaks from one to the next
                decisions = [entry.fresh(req.seed).decide(o) for o in req.observations]
            else:
                decisions = planner.decide_batch(req.observations)
            if len(decisions) != n:
                raise PlannerError(f"answered {len(decisions)} decisions for {n} observations")
            out = [
                _decision_dict(d, o.allowed_moves, f"observations[{i}]")
                for i, (d, o) in enumerate(zip(decisions, req.observations))
            ]
        except Exception as e:
            return _planner_failure(req.planner, e), req.planner, n
        payload = {"planner": req.planner, "model_version": entry.model_version, "decisions": out}
        return json_response(payload), req.planner, n


def _planner_failure(name: str, e: Exception) -> Response:
    if isinstance(e, PlannerError):
        return error_response(422, f"planner {name!r} {e}")
    log.warning("planner %s failed: %s: %s", name, type(e).__name__, e)
    return error_response(422, f"planner {name!r} could not decide for this observation: {type(e).__name__}: {e}")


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
    app.add_middleware(Guard, api_key=settings.api_key, max_body_bytes=settings.max_body_bytes, fast=fast)
    if settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins, allow_methods=["GET", "POST"],
                           allow_headers=["Content-Type", "X-API-Key", "Authorization"])
    return app


app = create_app()
