"""``serve``: run the planner service (uvicorn) with the common settings as options.

    python -m service --port 8000 --workers 2 --dqn-model runs/train/model

Written as a typer command so ``collector-sim`` can register it (``app.command()(serve)``).
Options become the service's ``COLLECTOR_SIM_*`` environment variables, which the workers inherit;
everything else (API key, limits) is read from the environment as usual. It runs uvicorn with the
service's connection limits (service.server: header and body timeouts, a connection cap).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

import typer


def serve(
    host: str = typer.Option("127.0.0.1", "--host", help="address to listen on"),
    port: int = typer.Option(8000, "--port", min=1, max=65535),
    workers: int = typer.Option(1, "--workers", min=1, help="worker processes (each loads every planner)"),
    dqn_model: Optional[Path] = typer.Option(None, "--dqn-model", help="checkpoint for the dqn planner"),
    planners: Optional[str] = typer.Option(None, "--planners", help="comma-separated planners to serve (default: all)"),
    log_level: str = typer.Option("info", "--log-level"),
) -> None:
    """Serve the planners over HTTP (schema at /openapi.json; /docs with COLLECTOR_SIM_DOCS=true)."""
    import json

    from service.server import run

    if dqn_model is not None:
        if not (dqn_model.exists() or dqn_model.with_suffix(".json").exists()):
            typer.echo(f"error: --dqn-model: {dqn_model} does not exist", err=True)
            raise typer.Exit(2)
        os.environ["COLLECTOR_SIM_DQN_MODEL_PATH"] = str(dqn_model.resolve())
    if planners:
        os.environ["COLLECTOR_SIM_PLANNERS"] = json.dumps([p.strip() for p in planners.split(",") if p.strip()])
    run("service.app:app", host=host, port=port, workers=workers, log_level=log_level)


def main() -> None:
    typer.run(serve)
