"""Run the service under uvicorn with its connection limits: ``python -m service`` (service.cli)
and the tests and benchmarks (service.testing) start it through :func:`run`.

uvicorn closes a kept-alive connection that stays idle (``timeout_keep_alive``) and answers 503
when too many connections or requests are open (``limit_concurrency``), but it waits forever for
the first request of a new connection and for headers or a body that trickle in. The protocol
below (uvicorn's httptools protocol, chosen with uvicorn's ``http`` setting) adds:

* a header timeout: a connection must deliver a request's headers within ``header_timeout_s`` of
  opening (or of the request's first byte); else 408 and the connection is closed;
* a body timeout: the body must be complete within ``body_timeout_s`` of the headers (408, closed);
* a hard cap: a connection beyond ``max_connections`` is answered 503 (with ``Retry-After``) and
  closed at once, so idle sockets cannot use up the process's file descriptors.

The settings are ``COLLECTOR_SIM_MAX_CONNECTIONS``, ``..._KEEP_ALIVE_S``, ``..._HEADER_TIMEOUT_S``
and ``..._BODY_TIMEOUT_S`` (service.settings). Plain ``uvicorn service.app:app`` works too but has
only uvicorn's own limits: expose the service through ``python -m service`` or a reverse proxy
(docs/service.md).
"""

from __future__ import annotations

import asyncio
import sys

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

from service.settings import BadSetting, get_settings

PROTOCOL = "service.server:GuardedHttpProtocol"


def _canned(status: str, detail: bytes, extra: bytes = b"") -> bytes:
    body = b'{"detail":"' + detail + b'"}'
    return (b"HTTP/1.1 " + status.encode() + b"\r\ncontent-type: application/json\r\nconnection: close\r\n" + extra
            + b"content-length: " + str(len(body)).encode() + b"\r\n\r\n" + body)


FULL = _canned("503 Service Unavailable", b"too many open connections; try again shortly", b"retry-after: 1\r\n")
HEADERS_LATE = _canned("408 Request Timeout", b"the request headers did not arrive in time")
BODY_LATE = _canned("408 Request Timeout", b"the request body did not arrive in time")


class GuardedHttpProtocol(HttpToolsProtocol):
    limits: tuple[int, float, float] | None = None  # (max connections, header s, body s), read once

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        if GuardedHttpProtocol.limits is None:
            s = get_settings()
            GuardedHttpProtocol.limits = (s.max_connections, s.header_timeout_s, s.body_timeout_s)
        self._timer: asyncio.TimerHandle | None = None

    def _arm(self, seconds: float, answer: bytes) -> None:
        self._disarm()
        self._timer = self.loop.call_later(seconds, self._late, answer)

    def _disarm(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None

    def _late(self, answer: bytes) -> None:
        self._timer = None
        if self.transport.is_closing():
            return
        if self.cycle is None or not self.cycle.response_started:
            self.transport.write(answer)
        self.transport.close()

    def connection_made(self, transport) -> None:
        super().connection_made(transport)
        if len(self.connections) > self.limits[0]:
            transport.write(FULL)
            transport.close()
            return
        self._arm(self.limits[1], HEADERS_LATE)

    def connection_lost(self, exc) -> None:
        self._disarm()
        super().connection_lost(exc)

    def on_message_begin(self) -> None:
        super().on_message_begin()
        if self._timer is None:
            self._arm(self.limits[1], HEADERS_LATE)

    def on_headers_complete(self) -> None:
        self._arm(self.limits[2], BODY_LATE)
        super().on_headers_complete()

    def on_message_complete(self) -> None:
        self._disarm()
        super().on_message_complete()


def run(app: str = "service.app:app", host: str = "127.0.0.1", port: int = 8000, workers: int = 1,
        log_level: str = "info", access_log: bool = True, app_dir: str | None = None) -> None:
    import uvicorn

    try:
        s = get_settings()
    except BadSetting as e:  # the one line the app itself prints under plain uvicorn
        sys.exit(f"collector-sim service: bad setting: {e}")
    uvicorn.run(app, host=host, port=port, workers=workers, log_level=log_level, access_log=access_log,
                app_dir=app_dir, http=PROTOCOL, timeout_keep_alive=s.keep_alive_s,
                limit_concurrency=s.max_connections + 1)  # our cap closes the connection over it


def main(argv: list[str] | None = None) -> None:
    """``python -m service.server APP --host H --port P [--app-dir DIR] [--log-level L] [--no-access-log]``"""
    import argparse

    p = argparse.ArgumentParser(prog="python -m service.server")
    p.add_argument("app", nargs="?", default="service.app:app")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--app-dir", default=None)
    p.add_argument("--log-level", default="info")
    p.add_argument("--no-access-log", action="store_true")
    a = p.parse_args(argv)
    run(a.app, a.host, a.port, a.workers, a.log_level, not a.no_access_log, a.app_dir)


if __name__ == "__main__":
    main()
