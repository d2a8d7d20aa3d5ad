"""The prepared GPU check runs end to end (here on the CPU, at a tiny size)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.parity.conftest import reference_root

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_gpu_check_dry_run_on_cpu() -> None:
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "benchmarks" / "gpu_check.py"),
            "--device",
            "cpu",
            "--size",
            "32x64",
            "--train-size",
            "32x64",
            "--steps",
            "1",
            "--repeats",
            "1",
            "--presets",
            "mvster",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = proc.stdout
    assert "1. parity on cpu" in out and "FAILED" not in out
    if (reference_root() / "icg_mvsnet_trained" / "checkpoint.pth").is_file():
        assert "icg_mvsnet_trained: final depth equal 100.00%" in out
    assert re.search(r"^mvster\s+fp32", out, re.M) and re.search(r"^mvster\s+bf16", out, re.M)
    assert "AMP training steps" in out and "losses" in out
