"""The ``collector-sim`` console script's entry: what must hold before the CLI is imported.

- SIGTERM ends the command as an exception does, so the atomic writers remove their temporary
  files (``simulator.atomic``) and the open sweep's workers are stopped; exit 143.
- Ctrl-C during the imports (about half a second) exits 130 without a traceback.
- Standard output that cannot be written (a full disk, a closed pipe) is one line on stderr, exit 1.
"""

from __future__ import annotations

import os
import signal
import sys

from simulator.app.exit_codes import INTERRUPTED, TERMINATED


def _terminate(signum, frame) -> None:
    raise SystemExit(TERMINATED)


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's own flush at exit fails no more."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def main() -> None:
    signal.signal(signal.SIGTERM, _terminate)
    try:
        from simulator.app.cli import app

        app()
    except KeyboardInterrupt:
        sys.exit(INTERRUPTED)
    except OSError as e:
        _silence_stdout()
        try:
            where = f"{e.filename}: " if e.filename else ""
            print(f"error: {where}{e.strerror or e}", file=sys.stderr)
        except OSError:
            pass
        sys.exit(1)
