"""Every README command after the two set-up commands works as written, from the repository's
files: the code blocks are run in order by bash in a scratch folder that holds the project's
scenarios, examples and virtual environment (so nothing is written into the checkout), with the
service's port replaced by a free one. The set-up blocks themselves are what CI runs."""

from __future__ import annotations

import os
import re
import socket
import subprocess

import pytest

from tests.support import ROOT

SETUP_BLOCKS = 2


def bash_blocks() -> list[str]:
    return re.findall(r"```bash\n(.+?)\n```", (ROOT / "README.md").read_text(), flags=re.S)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.skipif(not (ROOT / ".venv" / "bin" / "activate").exists(), reason="needs the README's .venv")
def test_every_readme_command_after_set_up_succeeds_as_written(tmp_path):
    blocks = bash_blocks()[SETUP_BLOCKS:]
    assert any("source .venv/bin/activate" in b for b in blocks) and any("python -m service" in b for b in blocks)
    for name in ("scenarios", "examples", ".venv"):
        (tmp_path / name).symlink_to(ROOT / name)
    port = str(free_port())
    script = "\n".join(b.replace("8000", port) for b in blocks)
    # Any server a block leaves running is stopped with the script, by its own pid.
    wrapped = "set -euo pipefail\ntrap 'kill $(jobs -p) 2>/dev/null || true' EXIT\n" + script + "\n"
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    proc = subprocess.run(["bash", "-c", wrapped], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    assert (tmp_path / "runs" / "cmp" / "report.html").is_file()
    assert (tmp_path / "runs" / "static-tsp-1" / "metrics.json").is_file()
