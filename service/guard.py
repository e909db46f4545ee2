"""A pure-ASGI guard in front of the app: the API key, the request body's media type
(``application/json`` only: 415 otherwise, so a browser cannot post cross-site without a CORS
preflight) and size limit, the in-flight request count, and the fast path of the decision endpoints.

It reads a request's whole body (at most ``max_body_bytes``) before the app runs and replays it,
so an oversized body gets a clean 413 whether or not it announced its length, and the app never
sees half a body. Health, readiness and the API docs need no key (probes and browsers).

``fast`` maps ``(method, path)`` to a handler ``body -> Response``: those requests are answered
here, without FastAPI's routing and middleware stack (they are the hot path; the FastAPI routes of
the same paths call the same handlers and document them in OpenAPI). A handler must not raise.

Fair share: the planners run on the event loop, so a client sending expensive requests back to
back (a full batch, a new layout each time) would hold the loop nearly all the time. After a
decision that took ``c`` seconds (more than FAIR_THRESHOLD_S), the same connection's next decision
waits ``c * (1 / fair_share - 1)``: one connection gets at most ``fair_share`` of the worker when
its requests are expensive, and cheap requests are never delayed. It only waits when another
connection asked for a decision within the last second, so a lone client is served at once.
"""

from __future__ import annotations

import asyncio
import hmac
from time import monotonic

import orjson

HEALTH_PATHS = frozenset({"/healthz", "/readyz", "/v2/health/live", "/v2/health/ready"})
OPEN_PATHS = HEALTH_PATHS | {"/docs", "/docs/oauth2-redirect", "/openapi.json"}
BODY_METHODS = frozenset({"POST", "PUT", "PATCH"})
FAIR_THRESHOLD_S = 0.002  # decisions cheaper than this are never delayed


async def _send_error(send, status: int, detail: str, headers: tuple = ()) -> None:
    body = orjson.dumps({"detail": detail})
    await send({
        "type": "http.response.start",
        "status": status,
        "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()), *headers],
    })
    await send({"type": "http.response.body", "body": body})


def _key_from(headers: list[tuple[bytes, bytes]]) -> bytes | None:
    for name, value in headers:
        if name == b"x-api-key":
            return value
        if name == b"authorization" and value[:7].lower() == b"bearer ":
            return value[7:].strip()
    return None


def key_matches(headers: list[tuple[bytes, bytes]], api_key: bytes | None) -> bool:
    """The request carries ``api_key`` (constant-time compare); False when no key is configured."""
    if api_key is None:
        return False
    key = _key_from(headers)
    return key is not None and hmac.compare_digest(key, api_key)


def _is_json(headers: list[tuple[bytes, bytes]]) -> bool:
    for name, value in headers:
        if name == b"content-type":
            return value.split(b";", 1)[0].strip().lower() == b"application/json"
    return False


class Guard:
    def __init__(self, app, api_key: str | None, max_body_bytes: int, fast: dict | None = None,
                 on_reject=None, metrics=None, fair_share: float = 1.0):
        self.app = app
        self.metrics = metrics  # has an ``in_flight`` count
        self.fair_share = fair_share
        self._debt: dict = {}  # connection (client host, port) -> when its next decision may start
        self._recent = [(None, -1e9), (None, -1e9)]  # the last two connections asking, and when
        self.fast = fast or {}
        self.on_reject = on_reject or (lambda status: None)
        self.api_key = api_key.encode() if api_key else None
        self.max_body_bytes = max_body_bytes

    def _others_active(self, connection, now: float) -> bool:
        """Did another connection ask for a decision within the last second? (With nobody else to
        serve, an expensive connection need not wait.)"""
        return any(c != connection and now - t < 1.0 for c, t in self._recent)

    def _seen(self, connection, now: float) -> None:
        last = self._recent[-1]
        if last[0] == connection:
            self._recent[-1] = (connection, now)
        else:
            self._recent = [last, (connection, now)]

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        metrics = self.metrics
        if metrics is None:
            return await self._handle(scope, receive, send)
        metrics.in_flight += 1
        try:
            return await self._handle(scope, receive, send)
        finally:
            metrics.in_flight -= 1

    async def _handle(self, scope, receive, send):
        headers = scope["headers"]
        if self.api_key is not None and scope["path"] not in OPEN_PATHS:
            if not key_matches(headers, self.api_key):
                self.on_reject(401)
                return await _send_error(
                    send, 401, "missing or wrong API key (header X-API-Key or Authorization: Bearer)",
                    ((b"www-authenticate", b"Bearer"),),
                )
        if scope["method"] not in BODY_METHODS:
            return await self.app(scope, receive, send)
        if scope["path"].startswith("/v1/") and not _is_json(headers):
            self.on_reject(415)
            return await _send_error(send, 415, "the request body must be JSON: send Content-Type: application/json")
        limit = self.max_body_bytes
        for name, value in headers:
            if name == b"content-length":
                try:
                    announced = int(value)
                except ValueError:
                    self.on_reject(400)
                    return await _send_error(send, 400, "invalid Content-Length header")
                if announced > limit:
                    self.on_reject(413)
                    return await _send_error(send, 413, f"request body larger than {limit} bytes")
                break
        chunks, size = [], 0
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > limit:
                self.on_reject(413)
                return await _send_error(send, 413, f"request body larger than {limit} bytes")
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        body = chunks[0] if len(chunks) == 1 else b"".join(chunks)
        handler = self.fast.get((scope["method"], scope["path"]))
        if handler is not None:
            connection = scope.get("client")
            now = monotonic()
            if self._debt:
                wait = self._debt.pop(connection, 0.0) - now
                if wait > 0 and self._others_active(connection, now):  # its last one was expensive: others first
                    await asyncio.sleep(wait)
            self._seen(connection, now)
            t0 = monotonic()
            response = handler(body)
            cost = monotonic() - t0
            if cost > FAIR_THRESHOLD_S and self.fair_share < 1:
                if len(self._debt) > 10_000:  # closed connections leave entries behind
                    self._debt.clear()
                self._debt[connection] = monotonic() + cost * (1 / self.fair_share - 1)
            await send({"type": "http.response.start", "status": response.status_code, "headers": response.raw_headers})
            await send({"type": "http.response.body", "body": response.body})
            return
        replayed = False

        async def replay():
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        return await self.app(scope, replay, send)
