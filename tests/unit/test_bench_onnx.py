"""``benchmarks/bench_onnx.py --also``: a file that is not there is refused by name before
anything is exported."""

from __future__ import annotations

import sys

import pytest

from benchmarks import bench_onnx


def test_a_missing_also_file_is_named(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path
) -> None:
    missing = tmp_path / "other.onnx"
    monkeypatch.setattr(sys, "argv", ["bench_onnx.py", "--also", str(missing)])
    with pytest.raises(SystemExit) as exc:
        bench_onnx.main()
    assert exc.value.code == 2
    assert f"--also {missing}: no such file" in capsys.readouterr().err
