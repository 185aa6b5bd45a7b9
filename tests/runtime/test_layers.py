"""The runtime stays thin and below the report: no module of tea/runtime/ imports tea.report or tea.callbacks
(anywhere in the file, functions included), and the runner's module is at most ~300 lines."""

from __future__ import annotations

import ast
from pathlib import Path

RUNTIME = Path(__file__).resolve().parents[2] / "tea" / "runtime"


def imported(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names |= {f"{node.module}.{a.name}" for a in node.names}
    return names


def test_no_runtime_module_imports_the_report_or_the_callbacks():
    for py in RUNTIME.glob("*.py"):
        bad = {n for n in imported(py) if n.split(".")[:2] in (["tea", "report"], ["tea", "callbacks"])}
        assert not bad, (py.name, bad)


def test_the_runner_is_thin():
    assert len((RUNTIME / "runner.py").read_text().splitlines()) <= 300
