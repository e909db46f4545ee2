"""A planner service that answers well-formed HTTP with a body that is no decision (not ours, or
broken): `collector-sim run --planner-url` exits 2 naming the answer, never with a traceback (a
review found KeyError, TypeError, ValidationError and AttributeError tracebacks). The service is a
real HTTP server on 127.0.0.1, in a thread of the test, shut down by the test."""

from __future__ import annotations

import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest
from typer.testing import CliRunner

from simulator.app.cli import app

ROOT = Path(__file__).resolve().parent.parent
GOOD_LIST = {"planners": [{"name": "greedy", "available": True}]}


def serve(listing, answer) -> ThreadingHTTPServer:
    class Handler(BaseHTTPRequestHandler):
        def _send(self, obj) -> None:
            body = json.dumps(obj).encode()
            self.send_response(200)
            self.send_header("content-type", "application/json")
            self.send_header("content-length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def do_GET(self):
            self._send(listing)

        def do_POST(self):
            self.rfile.read(int(self.headers.get("content-length", 0)))
            self._send(answer)

        def log_message(self, *args):
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


@pytest.mark.parametrize("listing,answer,expect", [
    (GOOD_LIST, {"move": "up"}, "not a decision"),
    (GOOD_LIST, {}, "not a decision"),
    (GOOD_LIST, [1], "not a decision"),
    (GOOD_LIST, {"move": "north", "target": "x"}, "not a decision"),
    (GOOD_LIST, {"move": "hover"}, "not one of the scenario's moves"),  # paper.yaml has no hover
    ([1, 2], {"move": "north"}, "not a list of planners"),
    ({"planners": [5]}, {"move": "north"}, "not a list of planners"),
    # an episodic planner is asked through a session: an answer that opens none
    ({"planners": [{"name": "greedy", "available": True, "episodic": True}]}, {"move": "north"}, "not a session"),
    ({"planners": [{"name": "greedy", "available": True, "episodic": True}]}, [1], "not a session"),
])
def test_an_answer_that_is_no_decision_exits_2_naming_it(tmp_path, listing, answer, expect):
    server = serve(listing, answer)
    try:
        url = f"http://127.0.0.1:{server.server_address[1]}"
        res = CliRunner().invoke(app, ["run", str(ROOT / "scenarios" / "paper.yaml"), "-p", "greedy", "--planner-url",
                                       url, "--no-plots", "-q", "--out", str(tmp_path / "out")])
    finally:
        server.shutdown()
        server.server_close()
    assert res.exit_code == 2, res.output
    assert expect in res.output and "Traceback" not in res.output
    assert not (tmp_path / "out" / "metrics.json").exists()
