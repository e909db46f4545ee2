"""The layers of docs/architecture.md, read from the code's own imports (ast, nothing executed):
the simulator core imports nothing above it, no file imports itself through others, modules stay
small, no private torch API is called, and the planner the service loads does not need gymnasium."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("simulator", "planners", "service")
MAX_LINES = 400


def project_files() -> dict[str, Path]:
    """Module name -> file for every project module (tests and benches excluded)."""
    found = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


def imported_modules(path: Path, name: str, known: set[str]) -> set[str]:
    """Project modules that ``path`` imports anywhere (top level or inside functions)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            targets = [base] + [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in known:
                t = t.rpartition(".")[0]
            if t and t != name:
                out.add(t)
    return out


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    files = project_files()
    return {name: imported_modules(path, name, set(files)) for name, path in files.items()}


def is_core(module: str) -> bool:
    return module.startswith("simulator") and not module.startswith("simulator.app")


def test_the_simulator_core_imports_neither_planners_nor_service_nor_the_app(graph):
    upward = sorted(
        f"{m} -> {t}" for m, targets in graph.items() if is_core(m) for t in targets if not is_core(t)
    )
    assert upward == []


def test_planners_and_service_do_not_import_the_application_layer(graph):
    upward = sorted(
        f"{m} -> {t}" for m, targets in graph.items()
        if not m.startswith("simulator") for t in targets if t.startswith("simulator.app")
    )
    assert upward == []


def test_no_import_cycle_between_files(graph):
    """Tarjan's strongly connected components; a package's __init__ importing its own submodules
    is not a cycle of files that import each other, so edges into a package's own __init__ from
    inside the package are left out."""
    edges = {m: {t for t in ts if not m.startswith(t + ".")} for m, ts in graph.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    assert cycles == []


def test_the_cycle_check_sees_a_cycle(tmp_path):
    """The import reader resolves relative and absolute imports, so a planted cycle is found."""
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text("from pkg import b\n")
    b.write_text("def f():\n    from . import a\n")
    known = {"pkg", "pkg.a", "pkg.b"}
    assert imported_modules(a, "pkg.a", known) == {"pkg", "pkg.b"}
    assert imported_modules(b, "pkg.b", known) == {"pkg", "pkg.a"}


def test_no_module_is_longer_than_the_limit():
    long = {str(p.relative_to(ROOT)): n for p in project_files().values()
            if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert long == {}


PRIVATE_TORCH = re.compile(r"\btorch\._[a-z]|\baten\.|set_flush_denormal")


def test_no_private_torch_api():
    sources = list(project_files().values()) + sorted((ROOT / "bench").glob("*.py"))
    hits = [f"{p.relative_to(ROOT)}:{i}" for p in sources
            for i, line in enumerate(p.read_text().splitlines(), 1) if PRIVATE_TORCH.search(line)]
    assert hits == []


def test_the_served_planners_do_not_import_gymnasium():
    code = ("import sys\nfrom service.planner_pool import PlannerPool\nPlannerPool().load()\n"
            "print('gymnasium' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
