"""List lengths of a request body, checked on the parsed JSON before validation.

Validation reports every element of a list that is wrong, so a 500 KB body of 100,000 empty
observations (or 170,000 bad relay ids) would cost seconds of the worker's event loop and a reply
of 100 MB before ``service.limits`` could refuse its length. This pass reads only the lengths of
the lists that the limits bound (observations, each relay column, safe spots, moves, and relays
plus safe spots over the request) on orjson's parse of the body, and refuses the first one over
its limit with the limit's own 422. It runs for bodies over ``SHAPE_CHECK_BYTES``: a smaller body
cannot hold enough elements to matter, and the common single observation pays nothing.
"""

from __future__ import annotations

import orjson

from simulator.moves import Move
from simulator.observation import RelayTable

SHAPE_CHECK_BYTES = 4096
RELAY_COLUMNS = tuple(RelayTable.model_fields)


def _issue(loc: list, msg: str) -> dict:
    return {"loc": ["body", *loc], "msg": msg, "type": "too_long"}


def _length(node, name: str) -> int:
    value = node.get(name) if isinstance(node, dict) else None
    return len(value) if isinstance(value, list) else 0


def oversized(body: bytes, s) -> dict | None:
    """The 422 issue of the first list in ``body`` longer than the settings ``s`` allow, else None
    (also for a body that is not JSON: validation reports that)."""
    if len(body) <= SHAPE_CHECK_BYTES:
        return None
    try:
        data = orjson.loads(body)
    except orjson.JSONDecodeError:
        return None
    if not isinstance(data, dict):
        return None
    if isinstance(data.get("observations"), list):
        observations = data["observations"]
        if len(observations) > s.max_batch:
            return _issue(["observations"], f"{len(observations)} observations; at most {s.max_batch} per request")
        places = [["observations", i] for i in range(len(observations))]
    elif "observation" in data:
        observations, places = [data["observation"]], [["observation"]]
    else:
        return None
    points = 0
    for obs, where in zip(observations, places):
        relays = obs.get("relays") if isinstance(obs, dict) else None
        for name in RELAY_COLUMNS:
            n = _length(relays, name)
            if n > s.max_relays:
                return _issue([*where, "relays", name], f"{n} relays; this service takes at most {s.max_relays}")
        spots = _length(obs, "safe_spots")
        if spots > s.max_safe_spots:
            return _issue([*where, "safe_spots"], f"{spots} safe spots; this service takes at most {s.max_safe_spots}")
        moves = _length(obs, "allowed_moves")
        if moves > len(Move):
            return _issue([*where, "allowed_moves"], f"{moves} moves; there are {len(Move)}")
        points += _length(relays, "id") + spots
        if points > s.max_request_points:
            return _issue(where, f"{points} relays and safe spots so far; this service takes at most "
                          f"{s.max_request_points} per request")
    return None
