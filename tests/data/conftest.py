"""A tiny synthetic dataset shared by the data tests (rendered once per session)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from mvskit.synth import SynthDataset, generate


@pytest.fixture(scope="session")
def synth(tmp_path_factory: pytest.TempPathFactory) -> SynthDataset:
    """2 scenes x 5 views of 64x80, seed 0 (the size of every demo)."""
    root = tmp_path_factory.mktemp("synth") / "out"
    return generate(root, scenes=2, views=5, size=(64, 80), seed=0, progress=False)


@pytest.fixture
def synth_copy(synth: SynthDataset, tmp_path: Path) -> SynthDataset:
    """A private copy of :func:`synth` that a test may damage."""
    root = tmp_path / "copy"
    shutil.copytree(synth.root, root)
    return SynthDataset(root, root / "mvs", root / "dtu", list(synth.scans), synth.rig)


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    """Runs the installed ``mvskit`` console script."""
    exe = Path(sys.executable).with_name("mvskit")
    cmd = [str(exe)] if exe.is_file() else [sys.executable, "-m", "mvskit.cli"]
    return subprocess.run([*cmd, *args], capture_output=True, text=True, timeout=300)
