"""Finished episodes on disk: ``DIR/episodes/<scenario>__<planner>__<seed>.json``, one file each,
written atomically the moment the episode is back, so a killed sweep loses at most the episodes
that were running. The showcase trajectory PNG and replay page are written (atomically) before its JSON."""

from __future__ import annotations

import json
from pathlib import Path

from simulator import atomic as files
from simulator.app.compare.plan import EpisodeSpec


class EpisodeStore:
    def __init__(self, out: Path):
        self.root = Path(out) / "episodes"

    def path(self, spec: EpisodeSpec) -> Path:
        return self.root / f"{spec.key}.json"

    def trajectory_path(self, spec: EpisodeSpec) -> Path:
        return self.root / f"{spec.key}.trajectory.png"

    def finished(self) -> list[Path]:
        """Episode files (temporary files of an interrupted atomic write start with '.')."""
        return [p for p in self.root.glob("*.json") if not p.name.startswith(".")] if self.root.is_dir() else []

    def count(self) -> int:
        return len(self.finished())

    def remove_partial_writes(self) -> None:
        """Temporary files left by a write that a kill interrupted (never a finished episode)."""
        if self.root.is_dir():
            for p in self.root.glob(".*"):
                p.unlink(missing_ok=True)

    def save(self, spec: EpisodeSpec, record: dict) -> dict:
        record = dict(record)
        png = record.pop("trajectory_png", None)
        if png is not None:
            files.write_bytes(self.trajectory_path(spec), png)
            record["trajectory"] = self.trajectory_path(spec).name
        page = record.pop("replay_html", None)
        if page is not None:
            files.write_text(self.root / f"{spec.key}.replay.html", page)
            record["replay"] = f"{spec.key}.replay.html"
        files.write_text(self.path(spec), json.dumps(record, indent=1, sort_keys=True) + "\n")
        return record

    def load(self, spec: EpisodeSpec) -> dict | None:
        """The stored record of ``spec``, or None if absent, unreadable, or for another scenario content."""
        p = self.path(spec)
        try:
            record = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        if not isinstance(record, dict) or any(record.get(k) != v for k, v in spec.identity().items()):
            return None
        if spec.showcase and record.get("status") == "ok" and not self.trajectory_path(spec).is_file():
            return None
        record["order"] = list(spec.order)
        return record
