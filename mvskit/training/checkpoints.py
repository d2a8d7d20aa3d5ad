"""Training checkpoints of a run folder.

A training checkpoint is an mvskit checkpoint (format ``mvskit.checkpoint``, version,
resolved ``config``, ``model``, ``meta``, ``card``) that also holds ``optimizer``,
``scheduler``, ``scaler``, ``rng``, ``step`` and the data position (``epoch``,
``epoch_step``). It loads with ``torch.load(..., weights_only=True)`` and is written
atomically, so a run killed at any moment leaves only complete checkpoints. ``mvskit
infer`` and :func:`mvskit.load_network` read it like any other mvskit checkpoint.

Its card (:func:`training_story`) names the training data, the command line, the step and
epoch, and the latest validation metrics. The final checkpoint also goes to
``RUN/model.safetensors``: the weights, config and card alone, in the format that loads
without unpickling.
"""

from __future__ import annotations

import re
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, overload

from mvskit.network.checkpoint import (
    CheckpointError,
    command_line,
    load_checkpoint,
    save_checkpoint,
)

STEP_NAME = re.compile(r"^step_(\d+)\.ckpt$")


class _RunFile:
    """A file or folder of a run folder: ``RunPaths.root / name``."""

    def __init__(self, name: str) -> None:
        self.name = name

    @overload
    def __get__(self, paths: None, owner: type) -> _RunFile: ...

    @overload
    def __get__(self, paths: RunPaths, owner: type) -> Path: ...

    def __get__(self, paths: RunPaths | None, owner: type) -> Path | _RunFile:
        return self if paths is None else paths.root / self.name


@dataclass(frozen=True)
class RunPaths:
    """The files of a run folder."""

    root: Path

    config = _RunFile("config.yaml")
    checkpoints = _RunFile("checkpoints")
    final = _RunFile("model.ckpt")
    #: the final weights, config and card as safetensors
    weights = _RunFile("model.safetensors")
    train_csv = _RunFile("train_log.csv")
    val_csv = _RunFile("val_log.csv")
    tensorboard = _RunFile("tensorboard")

    def step_checkpoint(self, step: int) -> Path:
        return self.checkpoints / f"step_{step:08d}.ckpt"

    def step_checkpoints(self) -> list[tuple[int, Path]]:
        """``(step, path)`` of the step checkpoints, oldest first."""
        if not self.checkpoints.is_dir():
            return []
        found = []
        for path in self.checkpoints.iterdir():
            m = STEP_NAME.match(path.name)
            if m and path.is_file():
                found.append((int(m[1]), path))
        return sorted(found)

    def has_run(self) -> bool:
        return self.config.is_file() or self.final.is_file() or bool(self.step_checkpoints())


def latest_checkpoint(paths: RunPaths) -> Path | None:
    """The checkpoint with the most steps (``model.ckpt`` included), or ``None``."""
    candidates = [(step, path) for step, path in paths.step_checkpoints()]
    if paths.final.is_file():
        data = read_training_checkpoint(paths.final)
        candidates.append((int(data["step"]), paths.final))
    if not candidates:
        return None
    return max(candidates, key=lambda c: (c[0], c[1] == paths.final))[1]


def read_training_checkpoint(path: Path) -> dict[str, Any]:
    """An mvskit checkpoint with the training state a resume needs."""
    data = load_checkpoint(path)
    missing = [
        k for k in ("optimizer", "scheduler", "rng", "step", "epoch", "epoch_step") if k not in data
    ]
    if missing:
        raise CheckpointError(
            f"{path} holds weights but not the training state needed to resume "
            f"(missing: {', '.join(missing)})"
        )
    return data


def _argument(argv: list[str], flag: str) -> str | None:
    for i, arg in enumerate(argv):
        if arg == flag and i + 1 < len(argv):
            return argv[i + 1]
        if arg.startswith(flag + "="):
            return arg.split("=", 1)[1]
    return None


def training_data(payload: Mapping[str, Any], argv: list[str] | None = None) -> dict[str, Any]:
    """What a run was trained on: ``meta["data"]`` where the run recorded it (e.g. the
    datasets' descriptions), the config's ``data:`` section and, for ``mvskit train``, its
    ``--data``/``--val-data`` folders and ``--kind``."""
    meta = payload.get("meta") or {}
    recorded = meta.get("data")
    data: dict[str, Any] = dict(recorded) if isinstance(recorded, Mapping) else {}
    section = (payload.get("config") or {}).get("data")
    if section:
        data.setdefault("config", section)
    argv = list(sys.argv if argv is None else argv)
    if command_line(argv).startswith("mvskit train"):
        for flag, key in (
            ("--data", "train_folder"),
            ("--val-data", "val_folder"),
            ("--kind", "kind"),
        ):
            value = _argument(argv, flag)
            if value is not None:
                data[key] = str(Path(value).resolve()) if "folder" in key else value
    return data


def training_story(payload: Mapping[str, Any]) -> dict[str, Any]:
    """The card's story of a training checkpoint: training data, command, progress and the
    latest validation metrics (with the epoch they were measured after)."""
    meta = payload.get("meta") or {}
    training: dict[str, Any] = {"data": training_data(payload), "step": payload.get("step")}
    epoch, epoch_step = payload.get("epoch"), payload.get("epoch_step")
    per_epoch = meta.get("steps_per_epoch")
    if isinstance(epoch, int) and isinstance(epoch_step, int) and isinstance(per_epoch, int):
        training["epochs_completed"] = epoch + (1 if epoch_step >= per_epoch else 0)
    for key in ("samples_seen", "steps_per_epoch", "world_size", "threads"):
        if key in meta:
            training[key] = meta[key]
    validation = dict(payload.get("validation") or {})
    if validation and payload.get("validated_epoch", -1) >= 0:
        training["validated_after_epoch"] = int(payload["validated_epoch"]) + 1
    return {
        "origin": {"kind": "trained", "by": "mvskit train"},
        "training": training,
        "validation": validation,
        "command": command_line(),
    }


def write_training_checkpoint(path: Path, payload: dict[str, Any]) -> Path:
    """Writes a training checkpoint with its card; the final one (``RUN/model.ckpt``) also
    as ``RUN/model.safetensors`` (weights, config, meta and card only)."""
    story = training_story(payload)
    save_checkpoint(path, payload, story=story)
    paths = RunPaths(path.parent)
    if path == paths.final:
        weights: dict[str, Any] = {
            k: payload[k] for k in ("config", "model", "meta") if k in payload
        }
        save_checkpoint(paths.weights, weights, story=story, format="safetensors")
    return path


def prune(paths: RunPaths, keep: int) -> None:
    """Deletes all but the ``keep`` newest step checkpoints."""
    for _step, path in paths.step_checkpoints()[:-keep]:
        path.unlink(missing_ok=True)


def remove_stale_temporaries(paths: RunPaths) -> None:
    """Removes temporary files an interrupted atomic write left behind."""
    for folder in (paths.root, paths.checkpoints):
        if folder.is_dir():
            for tmp in folder.glob(".*.tmp"):
                tmp.unlink(missing_ok=True)
