"""``torchrun --nproc_per_node 2`` (gloo on CPU) against one process with the same global
batch: the same samples per step, so the same losses and weights within float rounding."""

from __future__ import annotations

import csv
from pathlib import Path

import torch

from tests.training.conftest import console_script, run, train_args

BN = ("running_mean", "running_var", "num_batches_tracked")


def _args(data: Path, out: Path, *extra: str) -> list[str]:
    sets = ["data.val.scans=[scan3]", "train.max_steps=3", "train.log_every=1"]
    sets.append("train.num_workers=0")
    return train_args(data, out, sets, "--device", "cpu", *extra)


def _losses(run_dir: Path) -> list[float]:
    with (run_dir / "train_log.csv").open() as f:
        return [float(r["loss"]) for r in csv.DictReader(f)]


def test_two_workers_match_one_process(synth_small: Path, tmp_path: Path) -> None:
    ddp, single = tmp_path / "ddp", tmp_path / "single"
    run(
        [
            *console_script("torchrun"),
            "--standalone",
            "--nnodes",
            "1",
            "--nproc_per_node",
            "2",
            "-m",
            "mvskit.cli",
            *_args(synth_small, ddp),
        ]
    )
    run(
        [
            *console_script("mvskit"),
            *_args(synth_small, single, "--set", "train.micro_batch_size=1"),
        ]
    )

    a = torch.load(ddp / "model.ckpt", weights_only=True)
    b = torch.load(single / "model.ckpt", weights_only=True)
    assert a["meta"]["world_size"] == 2 and b["meta"]["world_size"] == 1
    assert a["step"] == b["step"] == 3
    num = den = 0.0
    for key, value in b["model"].items():
        if key.endswith(BN):
            continue
        num += (a["model"][key].double() - value.double()).pow(2).sum().item()
        den += value.double().pow(2).sum().item()
    assert (num / den) ** 0.5 < 1e-4, f"weights differ: relative L2 {(num / den) ** 0.5:.2e}"
    la, lb = _losses(ddp), _losses(single)
    assert len(la) == len(lb) == 3  # rank 0 alone writes the log
    assert all(abs(x - y) <= 1e-4 * abs(y) for x, y in zip(la, lb)), (la, lb)
    assert len(list((ddp / "tensorboard").glob("events.*"))) == 1
    assert "ade" in a["validation"]
