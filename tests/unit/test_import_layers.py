"""The layer order of the package (docs/architecture.md), checked with import-linter.

The contracts live in ``pyproject.toml`` (``[tool.importlinter]``): the layers of
``mvskit``, the inner layers of the kernel, core naming no plugin, plugins using the public
plugin API only, and the two plugins being independent.
"""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = {
    "mvskit": ROOT / "mvskit",
    "mvskit_icg": ROOT / "plugins" / "icg" / "mvskit_icg",
    "mvskit_baselines": ROOT / "plugins" / "baselines" / "mvskit_baselines",
}


def _lint_imports(cwd: Path, pythonpath: list[Path]) -> subprocess.CompletedProcess[str]:
    exe = Path(sys.executable).with_name("lint-imports")
    if not exe.is_file():
        pytest.fail(f"import-linter is not installed in this environment ({exe} missing)")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(str(p) for p in pythonpath))
    return subprocess.run(
        [str(exe), "--no-cache"],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


def test_layer_contracts_hold() -> None:
    proc = _lint_imports(ROOT, [ROOT, *(p.parent for p in PACKAGES.values())])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "0 broken" in proc.stdout, proc.stdout


def _copy_tree(tmp: Path) -> Path:
    for name, src in PACKAGES.items():
        shutil.copytree(src, tmp / name, ignore=shutil.ignore_patterns("__pycache__"))
    text = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    assert tomllib.loads(text)["tool"]["importlinter"]["contracts"]
    (tmp / "pyproject.toml").write_text(text[text.index("[tool.importlinter]") :], "utf-8")
    return tmp


@pytest.mark.parametrize(
    ("module", "line", "contract"),
    [
        # an upward arrow: the kernel reaching into a job package
        ("mvskit/kernel/records.py", "import mvskit.training.run", "mvskit layers"),
        # the knot the kernel layers forbid: interfaces importing the registry
        ("mvskit/kernel/interfaces/loss.py", "import mvskit.kernel.registry", "kernel layers"),
        # a plugin importing a private job package
        ("mvskit_icg/cva.py", "import mvskit.training.run", "plugins use the public plugin API"),
    ],
)
def test_an_added_upward_import_breaks_the_contract(
    tmp_path: Path, module: str, line: str, contract: str
) -> None:
    tree = _copy_tree(tmp_path)
    target = tree / module
    target.write_text(target.read_text(encoding="utf-8") + f"\n{line}\n", encoding="utf-8")
    proc = _lint_imports(tree, [tree])
    assert proc.returncode != 0, proc.stdout
    assert f"{contract}" in proc.stdout and "BROKEN" in proc.stdout, proc.stdout


def _function_imports(path: Path) -> list[tuple[int, str]]:
    """(line, text) of every import inside a function that has no ``# lazy:`` reason on
    its line or above it in the same block of imports (one reason serves a block)."""
    lines = path.read_text(encoding="utf-8").splitlines()
    bad = []
    for fn in ast.walk(ast.parse("\n".join(lines))):
        if not isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        for node in ast.walk(fn):
            if not isinstance(node, ast.Import | ast.ImportFrom):
                continue
            i = node.lineno - 1
            if "# lazy:" in lines[i]:
                continue
            j = i - 1
            reason = False
            while j >= 0:
                text = lines[j].strip()
                if text.startswith("# lazy:"):
                    reason = True
                    break
                if (
                    not text
                    or text.startswith(("import ", "from ", "#", ")"))
                    or text.endswith(",")
                ):
                    j -= 1
                    continue
                break
            if not reason:
                bad.append((node.lineno, lines[i].strip()))
    return bad


def test_imports_inside_functions_give_their_reason() -> None:
    problems = []
    for package in PACKAGES.values():
        for path in sorted(package.rglob("*.py")):
            for lineno, text in _function_imports(path):
                problems.append(f"{path.relative_to(ROOT)}:{lineno}: {text}")
    assert not problems, (
        "imports inside functions hide a module's dependencies; move them to the top, or "
        "give the reason (an optional heavy dependency, a command's start-up) in a "
        "'# lazy: ...' comment:\n" + "\n".join(problems)
    )


def test_an_unexplained_function_import_is_reported(tmp_path: Path) -> None:
    source = tmp_path / "mod.py"
    source.write_text(
        "def explained():\n"
        "    # lazy: a heavy optional dependency\n"
        "    import json\n"
        "\n"
        "    from os import path\n"
        "    return json, path\n"
        "\n"
        "\n"
        "def unexplained():\n"
        '    """Docstring."""\n'
        "\n"
        "    import csv\n"
        "    return csv\n",
        encoding="utf-8",
    )
    assert _function_imports(source) == [(12, "import csv")]
