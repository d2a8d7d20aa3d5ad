"""The compare package's internal layering: records, statistics and the report below the
runs, and no import inside a function unless it says why it is lazy."""

from __future__ import annotations

import ast
from pathlib import Path

import mvskit.compare

PACKAGE = Path(mvskit.compare.__file__).parent

#: module -> compare modules it may not import
FORBIDDEN = {
    "stats": {"records", "metrics", "analysis", "report", "runner", "comparison", "spec"},
    "records": {"analysis", "report", "runner", "comparison"},
    "metrics": {"analysis", "report", "runner", "comparison"},
    "analysis": {"report", "runner", "comparison"},
    "report": {"runner", "comparison", "spec", "data"},
    "runner": {"report", "comparison"},
}


def _imports(tree: ast.AST) -> list[tuple[ast.stmt, str]]:
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.append((node, node.module))
    return out


def test_modules_import_only_downwards() -> None:
    for name, forbidden in FORBIDDEN.items():
        tree = ast.parse((PACKAGE / f"{name}.py").read_text())
        imported = {m.removeprefix("mvskit.compare.") for _, m in _imports(tree)}
        assert not imported & forbidden, f"compare/{name}.py imports {imported & forbidden}"
    stats = ast.parse((PACKAGE / "stats.py").read_text())
    assert {m.split(".")[0] for _, m in _imports(stats)} <= {
        "__future__",
        "math",
        "collections",
        "dataclasses",
        "numpy",
        "scipy",
    }


def test_imports_inside_functions_say_why() -> None:
    for path in sorted(PACKAGE.glob("*.py")):
        lines = path.read_text().splitlines()
        tree = ast.parse("\n".join(lines))
        for func in ast.walk(tree):
            if not isinstance(func, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            for node, module in _imports(func):
                line = lines[node.lineno - 1]
                assert "# lazy: " in line, f"{path.name}:{node.lineno} imports {module} lazily"
