"""A planner that asks the planner service for every move (``collector-sim run --planner-url``).

It sends the Observation our simulator built, as JSON, to ``POST /v1/next-move`` over one kept-alive
HTTP connection, with the episode's seed (``reset``), so the service's planner decides exactly as the
same planner in-process and the run's metrics.json is identical. ``decide_batch`` uses
``POST /v1/next-moves`` for callers that step many simulations together.
"""

from __future__ import annotations

import os
from typing import Sequence

import httpx
import orjson

from simulator.moves import Move
from simulator.observation import Decision, Observation

API_KEY_ENV = "COLLECTOR_SIM_API_KEY"


class RemotePlannerError(RuntimeError):
    """The service is unreachable, or answered an error: the message says which and why."""


def _detail(response: httpx.Response) -> str:
    try:
        detail = response.json().get("detail", response.text)
    except (ValueError, AttributeError):
        detail = response.text
    if isinstance(detail, list):  # validation issues: "loc: msg; ..."
        detail = "; ".join(
            f"{'.'.join(str(p) for p in d.get('loc', []))}: {d.get('msg', '')}" if isinstance(d, dict) else str(d)
            for d in detail[:5]
        )
    text = str(detail)
    return text if len(text) <= 500 else text[:500] + "..."


class RemotePlanner:
    def __init__(self, url: str, planner: str, *, api_key: str | None = None, timeout_s: float = 30.0,
                 client: httpx.Client | None = None):
        self.url = url.rstrip("/")
        self.planner = planner
        self.seed: int | None = None
        key = api_key if api_key is not None else os.environ.get(API_KEY_ENV)
        headers = {"content-type": "application/json"}
        if key:
            headers["x-api-key"] = key
        self._client = client or httpx.Client(base_url=self.url, headers=headers, timeout=timeout_s)
        self._name_json = orjson.dumps(planner)
        self.model_version: str | None = None
        self.requests = 0

    @classmethod
    def connect(cls, url: str, planner: str, **options) -> RemotePlanner:
        """A planner for ``url`` that has checked the service is up and serves ``planner``."""
        if not url.startswith(("http://", "https://")):
            raise RemotePlannerError(f"{url!r} is not an http:// or https:// URL")
        try:
            remote = cls(url, planner, **options)
        except (httpx.InvalidURL, ValueError) as e:
            raise RemotePlannerError(f"{url!r} is not a usable URL: {e}") from None
        try:
            remote.check()
        except RemotePlannerError:
            remote.close()
            raise
        return remote

    # --- the planner contract -----------------------------------------------------------------

    def reset(self, seed: int | None = None) -> None:
        self.seed = seed

    def decide(self, observation: Observation) -> Decision:
        body = self._post("/v1/next-move", b'"observation":' + observation.model_dump_json().encode())
        return Decision(move=body["move"], target=body.get("target"), target_kind=body.get("target_kind"))

    def act(self, observation: Observation) -> Move:
        body = self._post("/v1/next-move", b'"observation":' + observation.model_dump_json().encode())
        return Move(body["move"])

    def decide_batch(self, observations: Sequence[Observation]) -> list[Decision]:
        items = b",".join(o.model_dump_json().encode() for o in observations)
        body = self._post("/v1/next-moves", b'"observations":[' + items + b"]")
        return [Decision(**d) for d in body["decisions"]]

    # --- the service ---------------------------------------------------------------------------

    def check(self) -> dict:
        """Fail early and clearly: is the service up, does it know the planner, is it available?"""
        info = self._get("/v1/planners")
        by_name = {p["name"]: p for p in info.get("planners", [])}
        entry = by_name.get(self.planner)
        if entry is None:
            raise RemotePlannerError(
                f"the planner service at {self.url} has no planner {self.planner!r}; it has: {', '.join(sorted(by_name))}"
            )
        if not entry.get("available", True):
            raise RemotePlannerError(
                f"planner {self.planner!r} is unavailable at {self.url}: {entry.get('error') or 'failed to load'}"
            )
        self.model_version = entry.get("model_version")
        return entry

    def close(self) -> None:
        self._client.close()

    def __enter__(self) -> RemotePlanner:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _get(self, path: str) -> dict:
        try:
            response = self._client.get(path)
        except httpx.HTTPError as e:
            raise RemotePlannerError(f"cannot reach the planner service at {self.url}: {str(e) or type(e).__name__}") from None
        return self._json(response, path)

    def _post(self, path: str, payload: bytes) -> dict:
        seed = b"null" if self.seed is None else str(int(self.seed)).encode()
        content = b'{"planner":' + self._name_json + b',"seed":' + seed + b"," + payload + b"}"
        try:
            response = self._client.post(path, content=content)
        except httpx.HTTPError as e:
            raise RemotePlannerError(f"cannot reach the planner service at {self.url}: {str(e) or type(e).__name__}") from None
        self.requests += 1
        return self._json(response, path)

    def _json(self, response: httpx.Response, path: str) -> dict:
        if response.status_code >= 400:
            raise RemotePlannerError(
                f"the planner service at {self.url} answered {response.status_code} to {path}: {_detail(response)}"
            )
        try:
            return orjson.loads(response.content)
        except orjson.JSONDecodeError:
            raise RemotePlannerError(f"the planner service at {self.url} answered {path} with invalid JSON") from None
