"""``collector-sim worlds``: write a fixed family of generated worlds as scenario files, for
``compare`` sweeps that select models (validation) or report them (test) on worlds no model was
trained or tuned on (planners/dqn/worlds.py, docs/dqn.md "Model selection")."""

from __future__ import annotations

import re
from pathlib import Path

import typer
import yaml

from simulator.app.console import console, fail

MAX_WORLDS = 1000
GENERATED = "# generated: collector-sim worlds "  # the first line of every file this command writes


def _generated(path: Path) -> bool:
    """Whether ``path`` starts as the files this command writes (a file without that line, the
    user's own, is never removed)."""
    with path.open("rb") as f:
        return f.read(len(GENERATED)) == GENERATED.encode()


def worlds(
    family: str = typer.Argument(..., help="validation or test"),
    out: Path = typer.Option(..., "--out", "-o", help="folder for <family>-NNN.yaml"),
    count: int = typer.Option(50, "--count", "-n", min=1, max=MAX_WORLDS, help="how many worlds (the first N of the family)"),
    horizon_h: float = typer.Option(24.0, "--horizon-h", min=0.5, max=24 * 7, help="episode length in hours"),
) -> None:
    """Write a fixed family of generated worlds (UAV and ground robot, any K) as scenario files."""
    from planners.dqn.worlds import world_family
    from simulator import atomic

    try:
        family_worlds = world_family(family, count, horizon_s=horizon_h * 3600.0)
    except ValueError as e:
        fail(str(e))
    names = {f"{w.name}.yaml" for w in family_worlds}
    try:
        for w in family_worlds:
            text = f"{GENERATED}{family} --count {count} --horizon-h {horizon_h:g}\n"
            atomic.write_text(out / f"{w.name}.yaml", text + yaml.safe_dump(w.model_dump(mode="json"), sort_keys=False))
        # the family's files an earlier, larger --count left would join a sweep over the folder
        stale = [p for p in out.glob(f"{family}-*.yaml") if re.fullmatch(rf"{family}-\d{{3,}}\.yaml", p.name)
                 and p.name not in names and _generated(p)]
        for p in stale:
            p.unlink()
    except OSError as e:
        fail(f"--out {out}: cannot write the worlds: {e}")
    removed = f" (removed {len(stale)} of an earlier, larger family)" if stale else ""
    console.print(f"wrote {count} {family} worlds to {out}{removed}", highlight=False)
