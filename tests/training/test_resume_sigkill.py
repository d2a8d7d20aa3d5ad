"""A run killed with SIGKILL and resumed ends with exactly the weights of an uninterrupted
run (CPU, deterministic mode, one thread), through the real ``mvskit train`` command."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import torch

from tests.training.conftest import console_script, one_thread_env, run, train_args

STEPS = 8


def _cmd(data: Path, out: Path, *extra: str) -> list[str]:
    sets = [
        "data.train.random_sources=true",
        "data.train.color_jitter=[0.3, 0.3]",
        "train.epochs=2",
        "train.checkpoint_every=2",
        "train.log_every=1",
        "train.num_workers=1",
    ]
    return [*console_script("mvskit"), *train_args(data, out, sets, "--deterministic", *extra)]


def test_sigkill_then_resume_equals_uninterrupted(synth_small: Path, tmp_path: Path) -> None:
    # 9 samples, global batch 2: 4 steps per epoch, 8 in all, with augmentation drawn per
    # sample and a loader worker
    killed = tmp_path / "killed"
    proc = subprocess.Popen(
        _cmd(synth_small, killed),
        env=one_thread_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    target = killed / "checkpoints" / "step_00000004.ckpt"
    deadline = time.monotonic() + 240
    while not target.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL, f"the run ended before the kill:\n{err}"
    assert target.exists() and not (killed / "model.ckpt").exists()

    resumed = run(_cmd(synth_small, killed, "--resume"))
    assert "resuming from" in resumed.stdout
    straight = tmp_path / "straight"
    run(_cmd(synth_small, straight))

    a = torch.load(straight / "model.ckpt", weights_only=True)
    b = torch.load(killed / "model.ckpt", weights_only=True)
    assert a["step"] == b["step"] == STEPS
    assert a["model"].keys() == b["model"].keys()
    for key, value in a["model"].items():
        assert torch.equal(value, b["model"][key]), f"{key} differs after the resume"
    for pa, pb in zip(a["optimizer"]["state"].values(), b["optimizer"]["state"].values()):
        assert all(torch.equal(pa[k], pb[k]) for k in pa)
    rows_a = (straight / "train_log.csv").read_text().splitlines()
    rows_b = (killed / "train_log.csv").read_text().splitlines()
    strip = lambda rows: [",".join(r.split(",")[:-2]) for r in rows]  # noqa: E731 (drop speeds)
    assert strip(rows_a) == strip(rows_b) and len(rows_a) == STEPS + 1
