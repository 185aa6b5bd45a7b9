"""The package's shape: no import cycles among tea's modules (imports anywhere in a file count, inside functions
too), the layering of pyproject's import-linter contract, and imports inside functions only for heavy optional
libraries."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

TEA = Path(__file__).resolve().parents[1] / "tea"

# libraries heavy or optional enough to be imported where they are used (so `import tea` and --help stay fast)
HEAVY = {"torch", "torchvision", "transformers", "accelerate", "peft", "safetensors", "huggingface_hub", "tokenizers",
         "sam2", "wandb", "matplotlib", "cv2", "optuna", "playwright", "scipy", "submitit", "ray", "hydra",
         "hydra_plugins", "pydantic", "urllib3", "tenacity", "openai", "httpx", "PIL", "pycocotools", "tqdm", "rich",
         "yaml", "psutil", "statsmodels", "rerun",
         "omegaconf"}  # omegaconf (~0.1 s with antlr4 and yaml): kept out of tea.core's import path


def _modules() -> dict[str, Path]:
    mods = {}
    for p in TEA.rglob("*.py"):
        parts = list(p.relative_to(TEA.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = p
    return mods


def _targets(mod: str, path: Path, node: ast.AST, mods: dict[str, Path]) -> list[str]:
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
    else:
        base = node.module or ""
        if node.level:
            pkg = mod.split(".")
            if path.name != "__init__.py":
                pkg = pkg[:-1]
            pkg = pkg[: len(pkg) - (node.level - 1)]
            base = ".".join(pkg + ([base] if base else []))
        names = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
    out = []
    for t in names:
        while t and t not in mods:
            t = t.rpartition(".")[0]
        if t and t != mod:
            out.append(t)
    return out


def import_graph() -> dict[str, set[str]]:
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, p in mods.items():
        for node in ast.walk(ast.parse(p.read_text(), str(p))):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                graph[m].update(_targets(m, p, node, mods))
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = 0
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
    return out


def test_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles():
    assert cycles(import_graph()) == []


def test_runtime_never_imports_report():
    graph = import_graph()
    bad = [(m, t) for m, ts in graph.items() if m.startswith("tea.runtime") for t in ts if t.startswith("tea.report")]
    assert bad == []


def test_imports_inside_functions_are_heavy_optional_libraries_only():
    bad = []
    for p in TEA.rglob("*.py"):
        tree = ast.parse(p.read_text(), str(p))
        lazy_hooks = {n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "__getattr__"}
        for fn in ast.walk(tree):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)) or fn in lazy_hooks:
                continue  # a module's own __getattr__ (PEP 562) is the documented way to load a submodule on use
            for node in ast.walk(fn):
                if isinstance(node, ast.Import):
                    roots = [a.name.split(".")[0] for a in node.names]
                elif isinstance(node, ast.ImportFrom):
                    roots = ["." if node.level else (node.module or "").split(".")[0]]
                else:
                    continue
                bad += [f"{p.relative_to(TEA.parent)}:{node.lineno} {r}" for r in roots if r not in HEAVY]
    assert bad == []


# the interpreter's own scripts first: in a venv that is not activated (.ci/run), lint-imports is not on PATH
_LINT = shutil.which("lint-imports", path=str(Path(sys.executable).parent)) or shutil.which("lint-imports")


@pytest.mark.skipif(_LINT is None, reason="import-linter is not installed")
def test_import_linter_contract_holds():
    proc = subprocess.run([_LINT], cwd=TEA.parent, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-3000:]
