"""``infer`` and ``reconstruct`` run twice into one OUT: refused without a flag, finished
scans kept with ``--resume``, only mvskit's own files replaced with ``--overwrite``."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.errors.conftest import mvskit, stray_files


@pytest.mark.parametrize("command", ["infer", "reconstruct"])
def test_a_second_run_needs_overwrite_or_resume(
    command: str, dataset: Path, checkpoint: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    base = [command, checkpoint, "--data", dataset / "mvs", "--out", out, "--num-views", "3"]
    base += ["--no-progress", "--no-previews", "--num-workers", "0"]
    if command == "reconstruct":
        base.append("--no-eval")
    first = mvskit(*base)
    assert first.code == 0, first.err
    foreign = out / "mine.txt"
    foreign.write_text("not mvskit's\n")

    again = mvskit(*base)
    assert again.code == 5, again.err
    assert "pass --overwrite" in again.err and again.err.count("\n") == 1

    resumed = mvskit(*base, "--resume")
    assert resumed.code == 0, resumed.err
    assert "keeping 1 finished scan(s)" in resumed.out + resumed.err

    replaced = mvskit(*base, "--overwrite")
    assert replaced.code == 0, replaced.err
    assert foreign.read_text() == "not mvskit's\n"
    assert (out / "scan1" / "pair.txt").is_file()
    assert stray_files(out) == []
