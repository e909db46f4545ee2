"""Sessions: one episode of a planner that keeps memory between moves (``dqn-target`` flies to a
target it chose earlier). A session holds its own planner copy, reset with the episode's seed.

Steps are numbered from 0. Asking the step just answered again returns the same answer without
asking the planner (a client retrying after a lost response gets what it missed); the next step
advances; any other number is a conflict. Sessions idle for ``ttl_s`` are closed; at most
``max_sessions`` are open at once.
"""

from __future__ import annotations

import copy
import secrets
import time
from collections import OrderedDict
from dataclasses import dataclass, field

from planners.base import Planner
from service.planner_pool import PlannerEntry


class SessionNotFound(LookupError):
    pass


class SessionLimit(Exception):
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
    last_step: int = -1
    last_answer: dict | None = field(default=None, repr=False)


class SessionStore:
    def __init__(self, max_sessions: int, ttl_s: float, clock=time.monotonic):
        self.max_sessions, self.ttl_s, self.clock = max_sessions, ttl_s, clock
        self._sessions: OrderedDict[str, Session] = OrderedDict()  # least recently used first

    def __len__(self) -> int:
        return len(self._sessions)

    def sweep(self) -> None:
        cutoff = self.clock() - self.ttl_s
        while self._sessions:
            oldest = next(iter(self._sessions.values()))
            if oldest.touched > cutoff:
                break
            del self._sessions[oldest.id]

    def open(self, entry: PlannerEntry, seed: int | None) -> Session:
        self.sweep()
        if len(self._sessions) >= self.max_sessions:
            raise SessionLimit(f"{len(self._sessions)} sessions are open, the most this worker keeps; "
                               f"close some (DELETE /v1/sessions/ID) or wait {self.ttl_s:g} s for idle ones to expire")
        session = Session(secrets.token_urlsafe(16), entry, entry.fresh(seed), seed, self.clock())
        if session.planner is entry.planner:  # a stateless planner: a session still gets its own copy
            session.planner = copy.copy(entry.planner)
        self._sessions[session.id] = session
        return session

    def get(self, session_id: str) -> Session:
        self.sweep()
        session = self._sessions.get(session_id)
        if session is None:
            raise SessionNotFound(f"no open session {session_id!r} (never opened, closed, or idle over {self.ttl_s:g} s)")
        session.touched = self.clock()
        self._sessions.move_to_end(session_id)
        return session

    def close(self, session_id: str) -> None:
        if self._sessions.pop(session_id, None) is None:
            raise SessionNotFound(f"no open session {session_id!r}")

    @staticmethod
    def check_step(session: Session, step: int) -> bool:
        """True: a retry of the step just answered; False: the next step. Else StepConflict."""
        if step == session.last_step and session.last_answer is not None:
            return True
        if step == session.last_step + 1:
            return False
        raise StepConflict(f"step {step}: this session answered step {session.last_step} last; "
                           f"send step {session.last_step + 1} (or {session.last_step} again to repeat it)")
