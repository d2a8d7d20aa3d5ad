"""A small synthetic dataset shared by the end-to-end training tests (rendered once)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from mvskit.cli import main


@pytest.fixture(scope="session")
def synth_small(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """3 scenes x 3 views of 64x64 in the MVSNet layout (``<root>/mvs``, lists in
    ``<root>/lists``)."""
    root = tmp_path_factory.mktemp("synth") / "data"
    code = main(
        [
            "synth",
            str(root),
            "--scenes",
            "3",
            "--views",
            "3",
            "--size",
            "64x64",
            "--seed",
            "2",
            "--lights",
            "1",
            "--quiet",
        ]
    )
    assert code == 0
    return root


def console_script(name: str) -> list[str]:
    """The installed console script ``name`` of this environment."""
    path = Path(sys.executable).parent / name
    if not path.is_file():
        pytest.skip(f"console script {name} not found next to {sys.executable}")
    return [str(path)]


def one_thread_env() -> dict[str, str]:
    """Subprocess environment with one thread per process (what determinism needs, and
    what 2 cores can hold without oversubscription)."""
    env = dict(os.environ)
    env.update(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    return env


def run(cmd: list[str], timeout: float = 300) -> subprocess.CompletedProcess:
    proc = subprocess.run(
        cmd, env=one_thread_env(), capture_output=True, text=True, timeout=timeout
    )
    assert proc.returncode == 0, f"{' '.join(cmd)} failed:\n{proc.stdout}\n{proc.stderr}"
    return proc


def train_args(data: Path, out: Path, sets: list[str], *flags: str) -> list[str]:
    """``mvskit train`` arguments: the ICG preset on ``data``'s MVSNet layout with 3 views
    and a global batch of 2, then ``--set`` each of ``sets``, then ``flags``."""
    args = ["train", "icg_mvsnet", "--data", str(data / "mvs"), "--out", str(out), "--no-progress"]
    for item in ["data.kind=mvsnet", "data.options.num_views=3", "train.batch_size=2", *sets]:
        args += ["--set", item]
    return [*args, *flags]
