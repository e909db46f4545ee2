"""Request bodies: one pass of pydantic's JSON parser (strict, as the Observation is).

JSON has one number type, and JSON Schema counts ``537.0`` as an integer, so a client (or a JSON
library that writes every number as a float) may send an integral float for an integer field. The
strict parser refuses it; then, and only then (the hot path pays nothing), the body is parsed once
more with those values turned into integers. Any other problem stays a 422 naming the field.
That second pass reads and writes the body with the standard library's ``json``, which keeps
integers of any size (orjson reads those beyond 64 bits as floats, so a big integer elsewhere in
the body came back as a float and was blamed on its own field).
"""

from __future__ import annotations

import json

from pydantic import BaseModel, ValidationError


def _integral_floats(body: bytes, exc: ValidationError) -> bytes | None:
    spots = [e["loc"] for e in exc.errors(include_url=False, include_context=False)
             if e["type"] == "int_type" and isinstance(e.get("input"), float) and e["input"].is_integer()]
    if not spots:
        return None
    try:
        data = json.loads(body)
    except (ValueError, RecursionError):  # not JSON, or nested too deep: the first error stands
        return None
    changed = False
    for loc in spots:
        node = data
        for part in loc[:-1]:
            if isinstance(node, dict) and isinstance(part, str) and part in node:
                node = node[part]
            elif isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node):
                node = node[part]
            else:
                node = None
                break
        last = loc[-1] if loc else None
        if isinstance(node, dict) and isinstance(last, str) and isinstance(node.get(last), float):
            node[last], changed = int(node[last]), True
        elif isinstance(node, list) and isinstance(last, int) and 0 <= last < len(node) and isinstance(node[last], float):
            node[last], changed = int(node[last]), True
    if not changed:
        return None
    try:
        return json.dumps(data).encode()
    except (ValueError, RecursionError):
        return None


def parse(model: type[BaseModel], body: bytes):
    """``model`` from a JSON body; integral floats are accepted for integer fields."""
    try:
        return model.model_validate_json(body)
    except ValidationError as e:
        fixed = _integral_floats(body, e)
        if fixed is None:
            raise
        return model.model_validate_json(fixed)
