"""Atomic writes (``simulator.atomic``) with ordinary permissions: the temporary file that
``mkstemp`` creates is private (0600); a report is meant to be shared, so it gets what a plain
``open()`` would give (0666 minus the umask) before it replaces the target."""

from __future__ import annotations

import os
from pathlib import Path

from simulator.atomic import atomic_path


def _mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


MODE = _mode()


def write_bytes(path: str | Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
        os.chmod(tmp, MODE)


def write_text(path: str | Path, text: str) -> None:
    write_bytes(path, text.encode("utf-8"))
