"""The project's own set-up promises: the README's commands and what CI runs."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def readme_commands() -> list[str]:
    return re.findall(r"```bash\n(.+?)\n```", (ROOT / "README.md").read_text(), flags=re.S)


def test_ci_runs_the_readme_test_command():
    commands = readme_commands()
    test_cmd = next(c for c in commands if "pytest" in c)
    assert test_cmd in (ROOT / ".ci" / "run").read_text()


def test_readme_main_command_installs_then_runs_the_headline_scenario():
    main = next(c for c in readme_commands() if "collector-sim run" in c)
    assert "pip install" in main and main.endswith("collector-sim run scenarios/diurnal.yaml")
    assert (ROOT / "scenarios" / "diurnal.yaml").is_file()


def test_torch_stays_on_the_cpu_build_range():
    text = (ROOT / "pyproject.toml").read_text()
    assert '"torch>=2.4,<2.14"' in text
