"""kill -9 during each writing command (a real process, SIGKILL), then the next run: no
temporary file is left, and nothing partial took the place of an output."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from mvskit.io.output import SCRATCH
from tests.errors.conftest import mvskit, stray_files


def _kill_when(
    args: list[str],
    ready: Callable[[], bool],
    timeout: float = 60.0,
    sig: signal.Signals = signal.SIGKILL,
) -> int:
    """Starts ``mvskit ARGS``, sends ``sig`` as soon as ``ready()``; fails if it ended
    first. Returns the exit status."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "mvskit.cli", *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + timeout
    try:
        while not ready():
            if proc.poll() is not None:
                err = proc.stderr.read().decode() if proc.stderr else ""
                pytest.fail(f"the command ended before the kill ({proc.returncode}):\n{err}")
            if time.monotonic() > deadline:
                pytest.fail("the command never started writing")
            time.sleep(0.005)
        proc.send_signal(sig)
    finally:
        proc.wait(timeout=30)
        if proc.stderr:
            proc.stderr.close()
    if sig == signal.SIGKILL:
        assert proc.returncode == -signal.SIGKILL
    return proc.returncode


def test_kill_during_synth(tmp_path: Path) -> None:
    out = tmp_path / "synth"
    _kill_when(
        ["synth", str(out), "--scenes", "4", "--views", "4", "--size", "48x64", "--quiet"],
        lambda: any(p.name.startswith(".synth.") for p in tmp_path.iterdir()),
    )
    assert stray_files(tmp_path), "the kill came after the command finished writing"
    assert not out.exists()  # nothing partial in the output's place
    r = mvskit("synth", out, "--scenes", "1", "--views", "2", "--size", "16x16", "--quiet")
    assert r.code == 0, r.err
    assert stray_files(tmp_path) == []


def test_kill_during_fuse(tmp_path: Path) -> None:
    from mvskit.fusion.synthetic import synthetic_scene, write_mvsnet_scene

    scene = write_mvsnet_scene(synthetic_scene(6, 96, 128, seed=2), tmp_path / "scan1")
    out = tmp_path / "plys"
    _kill_when(
        ["fuse", str(scene), "--out", f"{out}/", "--no-progress"],
        lambda: any((out / SCRATCH).glob("*/.scan1.ply.*.body")),
    )
    assert list((out / SCRATCH).glob("*/*.body")), "nothing was being written at the kill"
    assert not (out / "scan1.ply").exists()
    r = mvskit("fuse", scene, "--out", f"{out}/", "--no-progress")
    assert r.code == 0, r.err
    assert (out / "scan1.ply").is_file() and stray_files(tmp_path) == []


def test_kill_during_infer(dataset: Path, checkpoint: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    depths = out / "scan1" / "depth_est"
    args = ["infer", str(checkpoint), "--data", str(dataset / "mvs"), "--out", str(out)]
    quiet = ["--num-workers", "0", "--no-previews", "--no-progress"]
    _kill_when([*args, *quiet], lambda: depths.is_dir() and any(depths.iterdir()))
    assert (out / SCRATCH).is_dir(), "the kill came after the command finished"
    assert not (out / "scan1" / "pair.txt").exists()  # the scan is not finished
    r = mvskit(*args, *quiet, "--overwrite")
    assert r.code == 0, r.err
    assert (out / "scan1" / "pair.txt").is_file() and stray_files(tmp_path) == []


def test_kill_during_reconstruct(dataset: Path, checkpoint: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    depths = out / "scan1" / "depth_est"
    args = ["reconstruct", str(checkpoint), "--data", str(dataset / "mvs"), "--out", str(out)]
    quiet = ["--num-workers", "0", "--no-previews", "--no-progress", "--no-eval"]
    _kill_when([*args, *quiet], lambda: depths.is_dir() and any(depths.iterdir()))
    assert stray_files(tmp_path), "the kill came after the command finished"
    assert not (out / "reconstruct.json").exists()
    r = mvskit(*args, *quiet, "--overwrite")
    assert r.code == 0, r.err
    assert (out / "reconstruct.json").is_file() and (out / "plys" / "scan1.ply").is_file()
    assert stray_files(tmp_path) == []


def test_sigterm_during_fuse_cleans_up_at_once(tmp_path: Path) -> None:
    """SIGTERM is an exit Python sees: exit 143, and the temporary files are gone without
    waiting for a next run (as is the output folder the command created)."""
    from mvskit.fusion.synthetic import synthetic_scene, write_mvsnet_scene

    scene = write_mvsnet_scene(synthetic_scene(6, 96, 128, seed=2), tmp_path / "scan1")
    out = tmp_path / "plys"
    code = _kill_when(
        ["fuse", str(scene), "--out", f"{out}/", "--no-progress"],
        lambda: (out / SCRATCH).is_dir(),
        sig=signal.SIGTERM,
    )
    assert code == 143
    assert not out.exists() and stray_files(tmp_path) == []
