"""Training checkpoints of a run folder.

A training checkpoint is an mvskit checkpoint (format ``mvskit.checkpoint``, version,
resolved ``config``, ``model``, ``meta``) that also holds ``optimizer``, ``scheduler``,
``scaler``, ``rng``, ``step`` and the data position (``epoch``, ``epoch_step``). It loads
with ``torch.load(..., weights_only=True)`` and is written atomically, so a run killed at
any moment leaves only complete checkpoints. ``mvskit infer`` and
:func:`mvskit.load_network` read it like any other mvskit checkpoint.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mvskit.network.checkpoint import CheckpointError, load_checkpoint, save_checkpoint

STEP_NAME = re.compile(r"^step_(\d+)\.ckpt$")


@dataclass(frozen=True)
class RunPaths:
    """The files of a run folder."""

    root: Path

    @property
    def config(self) -> Path:
        return self.root / "config.yaml"

    @property
    def checkpoints(self) -> Path:
        return self.root / "checkpoints"

    @property
    def final(self) -> Path:
        return self.root / "model.ckpt"

    @property
    def train_csv(self) -> Path:
        return self.root / "train_log.csv"

    @property
    def val_csv(self) -> Path:
        return self.root / "val_log.csv"

    @property
    def tensorboard(self) -> Path:
        return self.root / "tensorboard"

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


def write_training_checkpoint(path: Path, payload: dict[str, Any]) -> Path:
    return save_checkpoint(path, payload)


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
