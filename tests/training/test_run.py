"""A training run's folder: checkpoints, logs, resume rules."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
import torch

import mvskit
from mvskit.training.checkpoints import RunPaths
from mvskit.training.run import TrainingError, train
from tests.training.helpers import TINY, RandomScenes


def _run(out: Path, *extra: str, resume: bool = False, n: int = 6):
    return train(
        "icg_mvsnet",
        RandomScenes(n),
        out,
        val_set=RandomScenes(2),
        overrides=[*TINY, *extra],
        resume=resume,
        progress=False,
        log=lambda _m: None,
    )


def test_run_folder(tmp_path: Path) -> None:
    out = tmp_path / "run"
    result = _run(out)
    paths = RunPaths(out)
    assert result.step == 6 and result.epoch == 2 and result.checkpoint == paths.final
    assert [s for s, _ in paths.step_checkpoints()] == [3]  # 6 is the final one
    ckpt = torch.load(paths.final, weights_only=True)
    for key in ("config", "model", "optimizer", "scheduler", "rng", "step", "epoch_step"):
        assert key in ckpt, key
    assert ckpt["step"] == 6 and ckpt["config"]["train"]["batch_size"] == 2
    assert mvskit.load_config(ckpt["config"]) == mvskit.load_config(str(paths.config))
    net = mvskit.load_network(paths.final)
    assert not net.training
    rows = list(csv.DictReader(paths.train_csv.open()))
    assert [int(r["step"]) for r in rows] == list(range(1, 7))
    assert {"loss", "lr", "ce/stage4", "samples_per_s"} <= set(rows[0])
    val = list(csv.DictReader(paths.val_csv.open()))
    assert [int(r["epoch"]) for r in val] == [1, 2] and float(val[-1]["ade"]) > 0
    assert result.validation["ade"] == pytest.approx(float(val[-1]["ade"]))
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(paths.tensorboard))
    events.Reload()
    assert [e.step for e in events.Scalars("train/loss")] == list(range(1, 7))
    assert [e.step for e in events.Scalars("val/ade")] == [3, 6]
    assert events.Scalars("train/loss")[0].value == pytest.approx(float(rows[0]["loss"]))
    step_losses = [r.loss for r in result.history]
    assert step_losses == pytest.approx([float(r["loss"]) for r in rows], rel=1e-6)


def test_existing_run_needs_resume(tmp_path: Path) -> None:
    _run(tmp_path, "train.epochs=1", n=2)
    with pytest.raises(
        TrainingError, match="already holds a training run with checkpoints; pass --resume"
    ):
        _run(tmp_path, "train.epochs=1", n=2)


def test_resume_refuses_a_changed_recipe(tmp_path: Path) -> None:
    _run(tmp_path, "train.epochs=1", n=2)
    with pytest.raises(TrainingError, match="differs from the run's in train.optimizer.lr"):
        _run(tmp_path, "train.epochs=1", "train.optimizer.lr=0.1", n=2, resume=True)


def test_resume_continues_exactly_and_may_extend(tmp_path: Path) -> None:
    full = _run(tmp_path / "full", "train.epochs=3", n=4)
    part = _run(tmp_path / "part", "train.epochs=1", n=4)
    assert part.step == 2
    rest = _run(tmp_path / "part", "train.epochs=3", n=4, resume=True)
    assert rest.step == 6 and len(rest.history) == 4
    a = torch.load(full.checkpoint, weights_only=True)["model"]
    b = torch.load(rest.checkpoint, weights_only=True)["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    again = _run(tmp_path / "part", "train.epochs=3", n=4, resume=True)
    assert again.step == 6 and again.history == []
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(RunPaths(tmp_path / "part").tensorboard))
    events.Reload()
    assert [e.step for e in events.Scalars("train/loss")] == list(range(1, 7))


def test_a_run_leaves_the_kernel_settings_as_it_found_them(tmp_path: Path) -> None:
    before = torch.are_deterministic_algorithms_enabled()
    _run(tmp_path, "train.epochs=1", n=2)  # deterministic: true
    assert torch.are_deterministic_algorithms_enabled() == before


def test_resume_at_an_epoch_end_does_not_validate_twice(tmp_path: Path) -> None:
    """Step 3 ends epoch 1 and is a checkpoint step: the checkpoint must hold the epoch's
    validation, or a resume from it validates again and logs the epoch twice."""
    out = tmp_path / "run"
    _run(out)
    paths = RunPaths(out)
    assert [s for s, _ in paths.step_checkpoints()] == [3]
    assert torch.load(paths.step_checkpoint(3), weights_only=True)["validated_epoch"] == 0
    paths.final.unlink()  # as if the run had been killed after step 3
    _run(out, resume=True)
    val = list(csv.DictReader(paths.val_csv.open()))
    assert [int(r["epoch"]) for r in val] == [1, 2]
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(paths.tensorboard))
    events.Reload()
    assert [e.step for e in events.Scalars("val/ade")] == [3, 6]


def test_gradient_checkpointing_trains_the_same_steps(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from typing import get_args

    import mvskit.network.cascade as cascade
    from mvskit.kernel.config.jobs import TrainConfig

    field = TrainConfig.model_fields["gradient_checkpointing"].annotation
    assert get_args(get_args(field)[0]) == cascade.CHECKPOINT_PARTS
    plain = _run(tmp_path / "plain")
    calls: list[object] = []

    def counted(module, *args, **kwargs):
        calls.append(module)
        return torch.utils.checkpoint.checkpoint(module, *args, **kwargs)

    monkeypatch.setattr(cascade, "checkpoint", counted)
    ckpt = _run(tmp_path / "ckpt", "train.gradient_checkpointing=[features,regularizers]")
    assert calls, "train.gradient_checkpointing did not reach the network"
    assert [r.loss for r in ckpt.history] == [r.loss for r in plain.history]
    with pytest.raises(mvskit.ConfigError, match="gradient_checkpointing"):
        mvskit.load_config("icg_mvsnet", ["train.gradient_checkpointing=[fpn]"])
