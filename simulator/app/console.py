"""The one place the commands print errors and choose exit codes."""

from __future__ import annotations

import math
from pathlib import Path
from typing import NoReturn

import typer
from rich.console import Console
from rich.markup import escape

from simulator.budget import DEFAULT_LIMITS, Limits, limits_with
from simulator.scenario import Scenario, ScenarioError, load_scenario
from simulator.scenario_limits import MAX_SEED
from simulator.scenario_model import SEED

USAGE_ERROR = 2  # bad input: a file, a field, an option; every such error exits with this code

# Markup and emoji codes off by default: paths and names are printed as given ("p[/q]" made rich
# raise MarkupError, "a:x:b" printed an emoji); a print that uses markup asks for it.
console = Console(markup=False, emoji=False)
err_console = Console(stderr=True, markup=False, emoji=False)


def fail(message: str, code: int = USAGE_ERROR) -> NoReturn:
    """Print one paragraph ``error: message`` on stderr and exit with ``code`` (no traceback)."""
    err_console.print(f"[bold red]error:[/] {escape(message)}", markup=True, highlight=False, soft_wrap=True)
    raise typer.Exit(code)


def scenario_or_exit(path: Path, seed: int | None = None, limits: Limits | None = DEFAULT_LIMITS) -> Scenario:
    """The scenario at ``path`` (with ``--seed`` applied), or exit 2 naming the problem.

    The work budget is checked against ``limits`` (None: skipped); the seed does not change it.
    """
    if seed is not None:
        try:  # the file's seed bounds, checked before reading anything
            SEED.validate_python(seed)
        except ValueError:
            fail(f"--seed: must be an integer from 0 to {MAX_SEED} (got {seed})")
    try:
        s = load_scenario(path, limits=limits)
        return s.with_seed(seed) if seed is not None else s
    except ScenarioError as e:
        fail(str(e))


MAX_PACKETS_HELP = f"work budget: packet draws allowed (default {DEFAULT_LIMITS.max_packets:g}; docs/model.md, Limits)"
MAX_SLOTS_HELP = f"work budget: slots allowed (default {DEFAULT_LIMITS.max_slots:g}; docs/model.md, Limits)"


def budget_limits(max_packets: float | None, max_slots: float | None) -> Limits:
    """The default budget with the command's --max-packets / --max-slots, checked."""
    for flag, value in (("--max-packets", max_packets), ("--max-slots", max_slots)):
        if value is not None and not (math.isfinite(value) and value >= 1):
            fail(f"{flag}: must be a finite number of at least 1 (got {value:g})")
    return limits_with(max_packets=max_packets, max_slots=max_slots)
