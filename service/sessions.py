"""Sessions: one episode of a planner that keeps memory between moves (``dqn-target`` flies to a
target it chose earlier). A session holds its own planner copy, reset with the episode's seed.

Steps are numbered from 0. Asking the step just answered again returns the same answer without
asking the planner (a client retrying after a lost response gets what it missed); the next step
advances; any other number is a conflict. Sessions idle for ``ttl_s`` are closed; at most
``max_sessions`` are open at once, at most ``per_client`` for one client address; over either,
SessionLimit says when the oldest of them expires (the 429's Retry-After).

A session has an owner secret, returned once when it is opened: stepping or closing the session
needs it (compared in constant time), so knowing a session's id is not enough to use it.
"""

from __future__ import annotations

import copy
import hmac
import math
import secrets
import time
from collections import OrderedDict
from dataclasses import dataclass, field

from planners.base import Planner
from service.planner_pool import PlannerEntry


class SessionNotFound(LookupError):
    pass


class SessionLimit(Exception):
    def __init__(self, msg: str, retry_after_s: float):
        super().__init__(msg)
        self.retry_after_s = max(1, math.ceil(retry_after_s))


class WrongSecret(PermissionError):
    pass


class StepConflict(Exception):
    pass


@dataclass
class Session:
    id: str
    entry: PlannerEntry
    planner: Planner
    seed: int | None
    touched: float
    secret: str = field(default="", repr=False)
    client: str = ""
    last_step: int = -1
    last_answer: dict | None = field(default=None, repr=False)


class SessionStore:
    def __init__(self, max_sessions: int, ttl_s: float, clock=time.monotonic, per_client: int | None = None):
        self.max_sessions, self.ttl_s, self.clock = max_sessions, ttl_s, clock
        self.per_client = per_client or max_sessions
        self._sessions: OrderedDict[str, Session] = OrderedDict()  # least recently used first
        self._per_client: dict[str, int] = {}

    def __len__(self) -> int:
        return len(self._sessions)

    def sweep(self) -> None:
        cutoff = self.clock() - self.ttl_s
        while self._sessions:
            oldest = next(iter(self._sessions.values()))
            if oldest.touched > cutoff:
                break
            self._drop(oldest)

    def _drop(self, session: Session) -> None:
        del self._sessions[session.id]
        left = self._per_client.get(session.client, 0) - 1
        if left > 0:
            self._per_client[session.client] = left
        else:
            self._per_client.pop(session.client, None)

    def _retry_after(self, client: str | None) -> float:
        """Seconds until the least recently used session (of ``client``, if given) expires."""
        for s in self._sessions.values():  # least recently used first
            if client is None or s.client == client:
                return s.touched + self.ttl_s - self.clock()
        return 1.0

    def open(self, entry: PlannerEntry, seed: int | None, client: str = "") -> Session:
        self.sweep()
        if len(self._sessions) >= self.max_sessions:
            raise SessionLimit(f"{len(self._sessions)} sessions are open, the most this worker keeps; "
                               f"close some (DELETE /v1/sessions/ID) or wait for idle ones to expire "
                               f"({self.ttl_s:g} s)", self._retry_after(None))
        if self._per_client.get(client, 0) >= self.per_client:
            raise SessionLimit(f"this client has {self.per_client} sessions open, the most one client may; close "
                               f"some (DELETE /v1/sessions/ID) or wait for idle ones to expire ({self.ttl_s:g} s)",
                               self._retry_after(client))
        session = Session(secrets.token_urlsafe(16), entry, entry.fresh(seed), seed, self.clock(),
                          secret=secrets.token_urlsafe(24), client=client)
        if session.planner is entry.planner:  # a stateless planner: a session still gets its own copy
            session.planner = copy.copy(entry.planner)
        self._sessions[session.id] = session
        self._per_client[client] = self._per_client.get(client, 0) + 1
        return session

    def _owned(self, session_id: str, secret: str | None) -> Session:
        session = self._sessions.get(session_id)
        if session is None:
            raise SessionNotFound(f"no open session {session_id!r} (never opened, closed, or idle over {self.ttl_s:g} s)")
        if secret is None or not hmac.compare_digest(secret.encode(), session.secret.encode()):
            raise WrongSecret("missing or wrong session secret (header X-Session-Secret: the secret returned "
                              "when the session was opened)")
        return session

    def get(self, session_id: str, secret: str | None) -> Session:
        self.sweep()
        session = self._owned(session_id, secret)
        session.touched = self.clock()
        self._sessions.move_to_end(session_id)
        return session

    def close(self, session_id: str, secret: str | None) -> None:
        self.sweep()
        self._drop(self._owned(session_id, secret))

    @staticmethod
    def check_step(session: Session, step: int) -> bool:
        """True: a retry of the step just answered; False: the next step. Else StepConflict."""
        if step == session.last_step and session.last_answer is not None:
            return True
        if step == session.last_step + 1:
            return False
        raise StepConflict(f"step {step}: this session answered step {session.last_step} last; "
                           f"send step {session.last_step + 1} (or {session.last_step} again to repeat it)")
