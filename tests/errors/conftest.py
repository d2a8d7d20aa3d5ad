"""Shared inputs of the bad-input table: a tiny synthetic dataset, an untrained
checkpoint, and the inference output of it (what ``fuse`` reads)."""

from __future__ import annotations

import contextlib
import io
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import pytest

from mvskit import CascadeMVSNet, load_config, save_network
from mvskit.cli import main
from mvskit.synth import generate


@dataclass
class Result:
    code: int
    out: str
    err: str


def mvskit(*args: str | os.PathLike[str]) -> Result:
    """Runs ``mvskit ARGS`` in this process through the entry point's ``main``."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in args])
    return Result(code, out.getvalue(), err.getvalue())


def stray_files(root: Path) -> list[Path]:
    """Temporary files and folders that a write may leave: the scratch folder, hidden
    ``*.tmp``/``*.body`` files, unfinished atomic folders."""
    if not root.exists():
        return []
    found = []
    for path in root.rglob("*"):
        name = path.name
        if name == ".mvskit-tmp" or (
            name.startswith(".") and name.endswith((".tmp", ".body", ".old"))
        ):
            found.append(path)
    return found


@pytest.fixture(scope="session")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A synth folder: one scan of three 32x40 views (``mvs/`` is the MVSNet layout)."""
    root = tmp_path_factory.mktemp("errors") / "synth"
    generate(root, scenes=1, views=3, size=(32, 40), lights=1, progress=False)
    return root


@pytest.fixture
def mvs(dataset: Path, tmp_path: Path) -> Path:
    """A private copy of the MVSNet layout, to break."""
    copy = tmp_path / "mvs"
    shutil.copytree(dataset / "mvs", copy)
    return copy


@pytest.fixture(scope="session")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("ckpt") / "model.ckpt"
    save_network(CascadeMVSNet(load_config("icg_mvsnet")), path)
    return path


@pytest.fixture(scope="session")
def inferred(dataset: Path, checkpoint: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``mvskit infer`` of the dataset: OUT/scan1 is a scene ``fuse`` reads."""
    out = tmp_path_factory.mktemp("inferred") / "out"
    r = mvskit(
        "infer", checkpoint, "--data", dataset / "mvs", "--out", out,
        "--num-workers", "0", "--no-previews", "--no-progress",
    )  # fmt: skip
    assert r.code == 0, r.err
    return out


@pytest.fixture(scope="session")
def scene_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A scene in the MVSNet output layout (``fuse``'s input), from exact geometry."""
    # lazy: only the fusion cases need it
    from mvskit.fusion.synthetic import synthetic_scene, write_mvsnet_scene

    return write_mvsnet_scene(
        synthetic_scene(4, 24, 32, seed=1), tmp_path_factory.mktemp("scene") / "scan1"
    )
