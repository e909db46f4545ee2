"""Request bodies: one pass of pydantic's JSON parser (strict, as the Observation is).

JSON has one number type, and JSON Schema counts ``537.0`` as an integer, so a client (or a JSON
library that writes every number as a float) may send an integral float for an integer field. The
strict parser refuses it; then, and only then (the hot path pays nothing), the body is parsed again
with those values turned into integers. Any other problem stays a 422 naming the field.

- Lists report their first wrong element only (``fail_fast``), so an error at
  ``relays.x[0]`` stands for the whole field: every integral float at that field's place is
  turned, in every element of every list on the way (``observations[*].relays.x[*]``). A batch
  reports its first wrong observation only, so this is repeated while it fixes something
  (``ROUNDS`` times at most, more than there are integer places).
- The retry reads and writes the body with the standard library's ``json``, which keeps integers
  of any size (orjson reads those beyond 64 bits as floats, which the retry then wrote back as
  floats and blamed on their own field).
"""

from __future__ import annotations

import json

from pydantic import BaseModel, ValidationError

ROUNDS = 16  # more than the integer places of the request models (grid, position, relay ids and cells, spots)
MAX_ERRORS = 200  # a body with more problems than this is no float-writing client's: its first error stands
ANY = None  # a list index in a field's place: every element


def _places(exc: ValidationError) -> set[tuple]:
    """The places (list indices as ``ANY``) of the integer fields given an integral float; none
    when the body has more than ``MAX_ERRORS`` problems."""
    if exc.error_count() > MAX_ERRORS:
        return set()
    return {tuple(ANY if isinstance(part, int) else part for part in e["loc"])
            for e in exc.errors(include_url=False, include_context=False)
            if e["type"] == "int_type" and isinstance(e.get("input"), float) and e["input"].is_integer()}


def _turn(node, place: tuple) -> bool:
    """Turn the integral floats at ``place`` under ``node`` into integers; whether any was."""
    if not place:
        return False
    head, rest = place[0], place[1:]
    if head is ANY:
        if not isinstance(node, list):
            return False
        items = range(len(node))
    else:
        if not isinstance(node, dict) or head not in node:
            return False
        items = (head,)
    changed = False
    for key in items:
        value = node[key]
        if not rest:
            if isinstance(value, float) and value.is_integer():
                node[key], changed = int(value), True
        else:
            changed = _turn(value, rest) or changed
    return changed


def parse(model: type[BaseModel], body: bytes):
    """``model`` from a JSON body; integral floats are accepted for integer fields."""
    try:
        return model.model_validate_json(body)
    except ValidationError as e:
        first = e
    places = _places(first)
    if not places:
        raise first
    try:
        data = json.loads(body)
    except (ValueError, RecursionError):  # not JSON, or nested too deep: the first error stands
        raise first from None
    latest = first
    for _ in range(ROUNDS):
        if not any([_turn(data, place) for place in places]):
            raise latest
        try:
            return model.model_validate_json(json.dumps(data))
        except ValidationError as e:
            latest = e
            places = _places(e)
            if not places:
                raise
    raise latest
