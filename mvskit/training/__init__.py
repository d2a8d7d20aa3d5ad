"""Training: the ``train:`` config, optimisers, schedules, the trainer and its runs.

Heavy parts are imported on first use, so that :mod:`mvskit.config` can import the
config schema from here without importing the network.
"""

from __future__ import annotations

import importlib
from typing import Any

from mvskit.training.config import DataConfig, TrainConfig

_LAZY = {
    "train": "mvskit.training.run",
    "TrainResult": "mvskit.training.run",
    "TrainingError": "mvskit.training.run",
    "Trainer": "mvskit.training.trainer",
    "StepResult": "mvskit.training.trainer",
    "validate": "mvskit.training.validate",
    "StageTarget": "mvskit.training.targets",
    "stage_target": "mvskit.training.targets",
    "build_optimizer": "mvskit.training.optim",
    "build_scheduler": "mvskit.training.schedule",
    "WarmupMultiStepLR": "mvskit.training.schedule",
}

__all__ = ["DataConfig", "TrainConfig", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'mvskit.training' has no attribute {name!r}")
