"""Parity tests compare against fixtures made by the official implementations.

The fixture root is ``$MVSKIT_REFERENCE_DIR`` (default ``../shared/reference`` relative to
the repository root). Every size is read from the fixture files, so any fixture folder of
the same layout can be dropped in. A missing fixture folder skips its tests, except in CI
(``CI=true``), where it fails them: a clone without fixtures must not pass with parity
untested.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]


def reference_root() -> Path:
    root = Path(os.environ.get("MVSKIT_REFERENCE_DIR", "../shared/reference"))
    return root if root.is_absolute() else (REPO_ROOT / root).resolve()


def in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() in ("true", "1", "yes")


def fixture_dir(name: str) -> Path:
    """The fixture folder ``name`` under the reference root; skips when it is absent, and
    fails in CI."""
    path = reference_root() / name
    if not path.is_dir():
        reason = f"reference fixture {path} not present (set MVSKIT_REFERENCE_DIR)"
        if in_ci():
            pytest.fail(f"{reason}; CI=true runs parity and needs the fixtures", pytrace=False)
        pytest.skip(reason)
    return path


def fixture_case(name: str, file: str) -> dict[str, Any]:
    """Every array of the ``.npz`` file ``file`` of fixture ``name``; skips when absent."""
    path = fixture_dir(name) / file
    if not path.is_file():
        pytest.skip(f"{path} not present")
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if "tests/parity" in str(item.fspath):
            item.add_marker(pytest.mark.parity)
