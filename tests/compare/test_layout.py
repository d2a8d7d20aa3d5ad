"""The compare package's internal layering: records, statistics and the report below the
runs (imports inside functions are checked for the whole tree in
tests/unit/test_import_layers.py)."""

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
