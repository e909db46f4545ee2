"""Loading a scenario with errors a person can act on: file -> YAML -> Scenario -> work budget."""

from __future__ import annotations

import re
from pathlib import Path
from typing import TYPE_CHECKING

from pydantic import ValidationError

from simulator.scenario_model import Scenario, ScenarioError
from simulator.scenario_yaml import check_size, cut, parse_yaml, read_text, short_repr

if TYPE_CHECKING:
    from simulator.budget import Limits

MAX_LISTED = 20  # problems listed in one error message; the rest are counted
# One problem's text: our own checks' messages run to about 300 characters (the longest say how to
# fix the field) and pydantic's echo no input into them; only the field path comes from the file.
MAX_MESSAGE = 600

_LEADING_FIELD = re.compile(r"^([A-Za-z_][\w\[\]\.]*): (.*)$", re.S)
_UNION_FIELDS = {"traffic", "platform"}  # discriminated unions: pydantic puts the tag in the path
_DEFAULT = object()


def field_path(loc: tuple) -> str:
    parts: list[str] = []
    for i, p in enumerate(loc):
        if i > 0 and loc[i - 1] in _UNION_FIELDS and isinstance(p, str):
            continue  # drop the union tag ("constant", "uav"): it is the value the user wrote
        parts.append(f"[{p}]" if isinstance(p, int) else str(p))
    return ".".join(parts).replace(".[", "[")


def format_validation_error(source: str, err: ValidationError) -> str:
    lines = []
    errors = err.errors()
    for e in errors[:MAX_LISTED]:
        path = field_path(tuple(e["loc"]))
        got = e.get("input")
        shown = "" if isinstance(got, (dict, list)) or got is None else f" (got {short_repr(got)})"
        msg = e["msg"].removeprefix("Value error, ")
        inner = _LEADING_FIELD.match(msg)
        if inner:  # a model-level check names the field itself: fold it into the path
            path = ".".join(p for p in (path, inner.group(1)) if p)
            msg = inner.group(2)
        lines.append(f"  {cut(path) or '<top level>'}: {cut(msg, MAX_MESSAGE)}{shown}")
    if len(errors) > MAX_LISTED:
        lines.append(f"  ... and {len(errors) - MAX_LISTED} more")
    return f"{source}: invalid scenario, {len(errors)} problem(s):\n" + "\n".join(lines)


def parse_scenario(data: object, source: str = "<scenario>", *, limits: Limits | None = _DEFAULT) -> Scenario:
    """Validate ``data`` (a mapping, e.g. loaded YAML) as a Scenario and check its work budget.

    ``limits`` defaults to ``simulator.budget.DEFAULT_LIMITS``; pass ``None`` to skip the budget
    (the per-field bounds always hold).
    """
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: a scenario must be a mapping of fields, got {type(data).__name__}")
    check_size(data, source)
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as err:
        raise ScenarioError(format_validation_error(source, err)) from None
    except RecursionError:
        raise ScenarioError(f"{source}: nested too deeply") from None
    if limits is not None:
        from simulator.budget import DEFAULT_LIMITS, check_budget

        check_budget(scenario, DEFAULT_LIMITS if limits is _DEFAULT else limits, source)
    return scenario


def load_scenario(path: str | Path, *, limits: Limits | None = _DEFAULT) -> Scenario:
    """Read, validate and budget-check a scenario file (see ``parse_scenario`` for ``limits``)."""
    p = Path(path)
    return parse_scenario(parse_yaml(read_text(p), str(p)), str(p), limits=limits)
