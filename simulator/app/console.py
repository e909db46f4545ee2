"""The one place the commands print errors and choose exit codes."""

from __future__ import annotations

from pathlib import Path
from typing import NoReturn

import typer
from rich.console import Console
from rich.markup import escape

from simulator.scenario import Scenario, ScenarioError, load_scenario

USAGE_ERROR = 2  # bad input: a file, a field, an option; every such error exits with this code

console = Console()
err_console = Console(stderr=True)


def fail(message: str, code: int = USAGE_ERROR) -> NoReturn:
    """Print one paragraph ``error: message`` on stderr and exit with ``code`` (no traceback)."""
    err_console.print(f"[bold red]error:[/] {escape(message)}", highlight=False, soft_wrap=True)
    raise typer.Exit(code)


def scenario_or_exit(path: Path, seed: int | None = None) -> Scenario:
    try:
        s = load_scenario(path)
    except ScenarioError as e:
        fail(str(e))
    return s.with_seed(seed) if seed is not None else s
