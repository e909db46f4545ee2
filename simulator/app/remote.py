"""A planner that asks the planner service for every move (``collector-sim run --planner-url``).

It sends the Observation our simulator built, as JSON, to ``POST /v1/next-move`` over one kept-alive
HTTP connection, with the episode's seed (``reset``), so the service's planner decides exactly as the
same planner in-process and the run's metrics.json is identical. A planner the service marks
``episodic`` (it keeps memory within an episode) is asked through a session instead: ``reset`` opens
one, each move is a numbered step, and a step whose answer was lost is retried once (the service
answers a repeated step with the same move). ``decide_batch`` uses ``POST /v1/next-moves`` for
callers that step many simulations together.
"""

from __future__ import annotations

import os
from typing import Sequence

import httpx
import orjson

from planners.end_game import plays_end_game
from simulator.moves import Move
from simulator.observation import Decision, Observation
from simulator.scenario_yaml import short_repr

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
                 client: httpx.Client | None = None, session: bool | None = None):
        self.url = url.rstrip("/")
        self.planner = planner
        self.seed: int | None = None
        self.use_session = session  # None: decided by check() from the planner's ``episodic``
        self.session_id: str | None = None
        self.step = 0
        key = api_key if api_key is not None else os.environ.get(API_KEY_ENV)
        headers = {"content-type": "application/json"}
        if key:
            headers["x-api-key"] = key
        self._client = client or httpx.Client(base_url=self.url, headers=headers, timeout=timeout_s)
        self._name_json = orjson.dumps(planner)
        self.model_version: str | None = None
        self.max_batch: int | None = None  # the service's request limits for this planner (check())
        self.max_points: int | None = None
        self.end_game: dict | None = None  # its end game's limits (GET /v1/planners), if it has one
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
        if self.use_session:
            self._close_session()
            self._open_session()

    def _answer(self, observation: Observation) -> dict:
        self.requests += 1
        obs_json = observation.model_dump_json().encode()
        if not self.use_session:
            return self._post("/v1/next-move", b'"observation":' + obs_json)
        if self.session_id is None:
            self._open_session()
        content = b'{"step":' + str(self.step).encode() + b',"observation":' + obs_json + b"}"
        path = f"/v1/sessions/{self.session_id}/next-move"
        body = self._send(path, content, retries=1)
        self.step += 1
        return body

    def decide(self, observation: Observation) -> Decision:
        return self._decision(self._answer(observation))

    def act(self, observation: Observation) -> Move:
        return Move(self.decide(observation).move)

    def _decision(self, body) -> Decision:
        """The Decision in a service's answer; RemotePlannerError if it holds none (a service
        that is not ours, or a broken one, must not end a run in a traceback)."""
        try:
            return Decision(move=body["move"], target=body.get("target"), target_kind=body.get("target_kind"))
        except (KeyError, TypeError, AttributeError, ValueError) as e:  # pydantic's ValidationError is a ValueError
            raise RemotePlannerError(f"the planner service at {self.url} answered {short_repr(body)}, not a decision "
                                     f"({type(e).__name__})") from None

    def decide_batch(self, observations: Sequence[Observation]) -> list[Decision]:
        """As few /v1/next-moves requests as the service's limits for this planner allow (its
        ``max_batch`` observations and ``max_points`` relays plus safe spots, read by ``check``; one
        request when they are unknown). An observation over the points limit on its own is sent
        alone, and the service's 422 names the limit."""
        out = []
        for part in self._parts(observations):
            self.requests += 1
            items = b",".join(o.model_dump_json().encode() for o in part)
            body = self._post("/v1/next-moves", b'"observations":[' + items + b"]")
            decisions = body.get("decisions") if isinstance(body, dict) else None
            if not isinstance(decisions, list) or len(decisions) != len(part):
                raise RemotePlannerError(f"the planner service at {self.url} answered {short_repr(body)}, not "
                                         f"{len(part)} decisions")
            out += [self._decision(d) for d in decisions]
        return out

    def _parts(self, observations: Sequence[Observation]) -> list[list[Observation]]:
        most_obs = self.max_batch or len(observations)
        most_points = self.max_points or float("inf")
        eg = self.end_game
        parts: list[list[Observation]] = []
        points = late = 0
        for obs in observations:
            n = len(obs.relays.id) + len(obs.safe_spots)
            e = int(eg is not None and plays_end_game(obs, eg["window_slots"], eg["max_relays"]))
            if (not parts or len(parts[-1]) >= most_obs or points + n > most_points
                    or (e and late + e > eg["max_observations"])):
                parts.append([])
                points = late = 0
            parts[-1].append(obs)
            points += n
            late += e
        return parts

    # --- the service ---------------------------------------------------------------------------

    def check(self) -> dict:
        """Fail early and clearly: is the service up, does it know the planner, is it available?"""
        info = self._get("/v1/planners")
        try:
            by_name = {p["name"]: p for p in info.get("planners", [])}
        except (AttributeError, TypeError, KeyError):
            raise RemotePlannerError(f"{self.url}/v1/planners answered {short_repr(info)}, not a list of planners") from None
        entry = by_name.get(self.planner)
        if entry is not None and not isinstance(entry, dict):
            raise RemotePlannerError(f"{self.url}/v1/planners describes {self.planner!r} as {short_repr(entry)}")
        if entry is None:
            raise RemotePlannerError(
                f"the planner service at {self.url} has no planner {self.planner!r}; it has: {', '.join(sorted(by_name))}"
            )
        if not entry.get("available", True):
            raise RemotePlannerError(
                f"planner {self.planner!r} is unavailable at {self.url}: {entry.get('error') or 'failed to load'}"
            )
        self.model_version = entry.get("model_version")
        self.max_batch, self.max_points = entry.get("max_batch"), entry.get("max_points")
        self.end_game = _end_game_limits(entry.get("end_game"))
        if self.use_session is None:
            self.use_session = bool(entry.get("episodic", False))
        return entry

    def _open_session(self) -> None:
        seed = b"null" if self.seed is None else str(int(self.seed)).encode()
        info = self._send("/v1/sessions", b'{"planner":' + self._name_json + b',"seed":' + seed + b"}")
        session = info.get("session") if isinstance(info, dict) else None
        if not isinstance(session, str) or not session:
            raise RemotePlannerError(f"the planner service at {self.url} answered {short_repr(info)}, not a session")
        self.session_id, self.step = session, 0

    def _close_session(self) -> None:
        if self.session_id is not None:
            try:
                self._client.delete(f"/v1/sessions/{self.session_id}")
            except httpx.HTTPError:
                pass  # it expires on its own
            self.session_id = None

    def close(self) -> None:
        self._close_session()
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
        return self._send(path, b'{"planner":' + self._name_json + b',"seed":' + seed + b"," + payload + b"}")

    def _send(self, path: str, content: bytes, retries: int = 0) -> dict:
        for attempt in range(retries + 1):
            try:
                response = self._client.post(path, content=content)
                break
            except httpx.TransportError as e:
                if attempt == retries:
                    raise RemotePlannerError(
                        f"cannot reach the planner service at {self.url}: {str(e) or type(e).__name__}"
                    ) from None
            except httpx.HTTPError as e:
                raise RemotePlannerError(f"the planner service at {self.url} failed: {str(e) or type(e).__name__}") from None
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


def _end_game_limits(value) -> dict | None:
    """A service's ``end_game`` entry of a planner, if it is one a client can split batches by."""
    keys = ("window_slots", "max_relays", "max_observations")
    if isinstance(value, dict) and all(type(value.get(k)) is int and value[k] >= (0 if k == "max_relays" else 1)
                                       for k in keys):
        return {k: value[k] for k in keys}
    return None
