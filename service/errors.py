"""Error bodies: FastAPI's ``{"detail": ...}`` shape, with validation issues naming the field."""

from __future__ import annotations

import re

import orjson
from pydantic import ValidationError
from starlette.responses import Response

# A model validator's message starts with the field it is about: "relays.x: ...", "safe_spots[1]: ...".
_FIELD_PREFIX = re.compile(r"^(?:Value error, )?([A-Za-z_][\w]*(?:\.[A-Za-z_]\w*|\[\d+\])*): ")
_PART = re.compile(r"([A-Za-z_]\w*)|\[(\d+)\]")


def json_response(payload, status: int = 200) -> Response:
    return Response(orjson.dumps(payload), status_code=status, media_type="application/json")


def error_response(status: int, detail) -> Response:
    return json_response({"detail": detail}, status)


def _field_path(msg: str) -> list[str | int]:
    m = _FIELD_PREFIX.match(msg)
    if not m:
        return []
    return [name if name else int(index) for name, index in _PART.findall(m.group(1))]


MAX_ISSUES = 20  # issues listed in one 422; the rest are counted in a last one


def validation_issues(exc: ValidationError, prefix: tuple = ("body",)) -> list[dict]:
    issues = []
    errors = exc.errors(include_url=False, include_input=False, include_context=False)
    for err in errors[:MAX_ISSUES]:
        loc = [*prefix, *err["loc"]]
        if err["type"] == "value_error":
            extra = _field_path(err["msg"])
            # the validator of a nested model names fields relative to that model
            while extra and loc and loc[-1] == extra[0]:
                extra = extra[1:]
            loc += extra
        issues.append({"loc": [p if isinstance(p, (str, int)) else str(p) for p in loc],
                       "msg": err["msg"], "type": err["type"]})
    if len(errors) > MAX_ISSUES:
        issues.append({"loc": list(prefix), "msg": f"and {len(errors) - MAX_ISSUES} more problems",
                       "type": "too_many_errors"})
    return issues


def validation_response(exc: ValidationError, prefix: tuple = ("body",)) -> Response:
    return error_response(422, validation_issues(exc, prefix))
