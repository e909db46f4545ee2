"""What one worker does with a decision request: parse the body in one pass (pydantic's JSON
parser, strict), find the planner, decide, check the answer, encode it with orjson. Every path
returns a response (4xx/503 with a message), never raises; the FastAPI app (service.app) and the
ASGI fast path (service.guard) both call these handlers.
"""

from __future__ import annotations

import gc
import logging
from time import perf_counter

from pydantic import ValidationError
from starlette.responses import Response

from planners import navigation
from planners.dqn import encoding_geometry
from service import limits
from service.errors import error_response, json_response, validation_response
from service.metrics import ServiceMetrics
from service.parsing import parse
from service.planner_pool import PlannerNotFound, PlannerPool, PlannerUnavailable
from service.schemas import NextMoveRequest, NextMovesRequest, SessionRequest, SessionStepRequest
from service.sessions import SessionLimit, SessionNotFound, SessionStore, StepConflict, WrongSecret
from service.settings import ServiceSettings
from simulator.scenario_yaml import short_repr

log = logging.getLogger("collector_sim.service")


SECRET_COOKIE = "collector_sim_session_secret"


class PlannerError(Exception):
    """A planner raised, or answered something unusable, for a valid observation."""


MAX_TARGET_KIND = 64
# What a planner may raise on one observation and still be only that request's problem: a plugin
# calling sys.exit() too (uvicorn answered it with a bare 500); never a KeyboardInterrupt.
PLANNER_FAILURES = (Exception, SystemExit)


def _decision_dict(decision, allowed, where: str) -> dict:
    move = getattr(decision, "move", None)
    if move is None:
        raise PlannerError(f"answered no move ({where})")
    if move not in allowed:
        raise PlannerError(f"answered {getattr(move, 'value', move)!r}, not in {where}.allowed_moves")
    target, kind = getattr(decision, "target", None), getattr(decision, "target_kind", None)
    if target is not None:  # a plugin's NumPy ints would fail the encoding after the session stored them
        if not (isinstance(target, (list, tuple)) and len(target) == 2 and all(type(v) is int and v >= 0 for v in target)):
            raise PlannerError(f"answered target {short_repr(target)}, not two non-negative integers ({where})")
        target = list(target)
    if kind is not None and not (type(kind) is str and len(kind) <= MAX_TARGET_KIND):
        raise PlannerError(f"answered target_kind {short_repr(kind)}, not null or a string of at most "
                           f"{MAX_TARGET_KIND} characters ({where})")
    return {"move": move, "target": target, "target_kind": kind}


def _over_limit(observations, settings, entry, where) -> Response | None:
    issue = limits.check(observations, settings, entry.name, where, entry.encoder_tables, entry.costly,
                         entry.end_game)
    return None if issue is None else error_response(422, [issue])


def _single(i: int) -> tuple:
    return ("observation",)


def _batch(i: int) -> tuple:
    return ("observations", i)


class Service:
    """What one worker holds: settings, the planner pool and the metrics."""

    def __init__(self, settings: ServiceSettings):
        self.settings = settings
        self.pool: PlannerPool | None = None
        self.sessions = SessionStore(settings.max_sessions, settings.session_ttl_s,
                                     per_client=settings.max_sessions_per_client)
        self.metrics = ServiceMetrics(open_sessions=lambda: len(self.sessions))

    def start(self) -> None:
        s = self.settings
        names_with_models = {"dqn", *s.planner_models}
        paths = {n: s.model_path_for(n) for n in names_with_models if s.model_path_for(n) is not None}
        self.pool = PlannerPool(paths, s.extra_planners, s.planners).load()
        navigation.set_cache_budget(s.layout_cache_bytes)
        encoding_geometry.set_cache_budget(s.layout_cache_bytes)

    def served(self) -> list[str]:
        """The planners this worker answers for: the loaded ones, or (before start-up) those it will load."""
        if self.pool is None:
            s = self.settings
            return PlannerPool(None, s.extra_planners, s.planners).names()
        return sorted(self.pool.ready())

    def endpoint(self, label: str, decide):
        """``body -> Response`` for one decision endpoint: timed, counted, and never raising."""
        record = self.metrics.record

        def built() -> int:  # new tables of the static planners or of the learned planners' encoder
            return navigation.layouts_built() + encoding_geometry.layouts_built()

        seen = [built()]

        def handle(body: bytes) -> Response:
            t0 = perf_counter()
            try:
                response, planner, count = decide(body)
            except PLANNER_FAILURES as e:  # a bug of ours must still not become a 500
                log.exception("%s failed", label)
                response, planner, count = error_response(503, f"the service could not answer: {type(e).__name__}: {e}"), "(error)", 0
            if built() != seen[0]:
                # New layout tables (up to the cache's byte budget, many small objects): out of the
                # collector's way, or every full collection would scan them all (100-200 ms pauses
                # for a full cache). Young cycles are collected first, so only live objects are
                # frozen; frozen ones are still freed when the cache drops them.
                seen[0] = built()
                gc.collect(1)
                gc.freeze()
            record(label, planner, response.status_code, perf_counter() - t0, count)
            return response

        return handle

    def read(self, model, body: bytes):
        """(the request, None), or (None, its 422)."""
        try:
            return parse(model, body), None
        except ValidationError as e:
            return None, validation_response(e)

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
        req, problem = self.read(NextMoveRequest, body)
        if problem is not None:
            return problem, "(invalid)", 0
        found, problem = self.lookup(req.planner, req.seed)
        if problem is not None:
            return problem, self.label(req.planner), 0
        entry, planner = found
        obs = req.observation
        problem = _over_limit((obs,), self.settings, entry, _single)
        if problem is not None:
            return problem, req.planner, 0
        try:
            out = _decision_dict(planner.decide(obs), obs.allowed_moves, "observation")
        except PLANNER_FAILURES as e:  # a planner's failure on one observation is that request's problem
            return _planner_failure(req.planner, e), req.planner, 1
        out["planner"] = req.planner
        out["model_version"] = entry.model_version
        return json_response(out), req.planner, 1

    def open_session(self, body: bytes, client: str = "") -> tuple[Response, str, int]:
        req, problem = self.read(SessionRequest, body)
        if problem is not None:
            return problem, "(invalid)", 0
        try:
            session = self.sessions.open(self.pool.entry(req.planner), req.seed, client)
        except PlannerNotFound as e:
            return error_response(404, str(e)), "(unknown)", 0
        except PlannerUnavailable as e:
            return error_response(503, str(e)), req.planner, 0
        except SessionLimit as e:
            response = error_response(429, str(e))
            response.headers["retry-after"] = str(e.retry_after_s)
            return response, req.planner, 0
        response = json_response({
            "session": session.id, "secret": session.secret, "planner": req.planner,
            "model_version": session.entry.model_version, "seed": req.seed, "ttl_s": self.settings.session_ttl_s,
        }, 201)
        # The same secret as a cookie scoped to the session's own paths, so a client with a cookie jar
        # (httpx.Client, requests.Session) needs no code for it; SameSite keeps browsers from sending it
        # cross-site.
        response.set_cookie(SECRET_COOKIE, session.secret, path=f"/v1/sessions/{session.id}", httponly=True,
                            samesite="strict")
        return response, req.planner, 0

    def session_step(self, session_id: str, body: bytes, secret: str | None) -> tuple[Response, str, int]:
        req, problem = self.read(SessionStepRequest, body)
        if problem is not None:
            return problem, "(invalid)", 0
        try:
            session = self.sessions.get(session_id, secret)
            repeat = self.sessions.check_step(session, req.step)
        except SessionNotFound as e:
            return error_response(404, str(e)), "(unknown)", 0
        except WrongSecret as e:
            return error_response(403, str(e)), "(forbidden)", 0
        except StepConflict as e:
            return error_response(409, str(e)), "(conflict)", 0
        name = session.entry.name
        if not repeat:
            obs = req.observation
            problem = _over_limit((obs,), self.settings, session.entry, _single)
            if problem is not None:
                return problem, name, 0
            try:
                out = _decision_dict(session.planner.decide(obs), obs.allowed_moves, "observation")
            except PLANNER_FAILURES as e:
                return _planner_failure(name, e), name, 1
            out.update(planner=name, model_version=session.entry.model_version, session=session.id, step=req.step)
            response = json_response(out)  # encoded before the session moves on to the next step
            session.last_step, session.last_answer = req.step, out
            return response, name, 1
        return json_response(session.last_answer), name, 0

    def close_session(self, session_id: str, secret: str | None) -> Response:
        try:
            self.sessions.close(session_id, secret)
        except SessionNotFound as e:
            return error_response(404, str(e))
        except WrongSecret as e:
            return error_response(403, str(e))
        return Response(status_code=204)

    def next_moves(self, body: bytes) -> tuple[Response, str, int]:
        req, problem = self.read(NextMovesRequest, body)
        if problem is not None:
            return problem, "(invalid)", 0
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
        cap = self.settings.batch_limit(req.planner, entry.costly)
        if n > cap:
            return error_response(422, [{
                "loc": ["body", "observations"],
                "msg": f"{n} observations; at most {cap} per request for planner {req.planner!r}",
                "type": "too_long",
            }]), req.planner, 0
        problem = _over_limit(req.observations, self.settings, entry, _batch)
        if problem is not None:
            return problem, req.planner, 0
        try:
            if entry.episodic and not planner.fresh_batches:  # one planner per observation: no memory leaks
                decisions = [entry.fresh(req.seed).decide(o) for o in req.observations]
            else:
                decisions = planner.decide_batch(req.observations)
            if len(decisions) != n:
                raise PlannerError(f"answered {len(decisions)} decisions for {n} observations")
            out = [
                _decision_dict(d, o.allowed_moves, f"observations[{i}]")
                for i, (d, o) in enumerate(zip(decisions, req.observations))
            ]
        except PLANNER_FAILURES as e:
            return _planner_failure(req.planner, e), req.planner, n
        payload = {"planner": req.planner, "model_version": entry.model_version, "decisions": out}
        return json_response(payload), req.planner, n


def _planner_failure(name: str, e: BaseException) -> Response:
    if isinstance(e, PlannerError):
        return error_response(422, f"planner {name!r} {e}")
    log.warning("planner %s failed: %s: %s", name, type(e).__name__, e)
    return error_response(422, f"planner {name!r} could not decide for this observation: {type(e).__name__}: {e}")
