"""Training: optimisers, schedules, the trainer and its runs.

The ``train:`` and ``data:`` config schemas live with the other configs in
:mod:`mvskit.kernel.config.jobs`; they are re-exported here for convenience.
"""

from __future__ import annotations

from mvskit.kernel.config.jobs import DataConfig, TrainConfig
from mvskit.losses.targets import StageTarget, stage_target
from mvskit.training.optim import build_optimizer
from mvskit.training.run import TrainingError, TrainResult, train
from mvskit.training.schedule import WarmupMultiStepLR, build_scheduler
from mvskit.training.trainer import StepResult, Trainer
from mvskit.training.validate import validate

__all__ = [
    "DataConfig",
    "StageTarget",
    "StepResult",
    "TrainConfig",
    "TrainResult",
    "Trainer",
    "TrainingError",
    "WarmupMultiStepLR",
    "build_optimizer",
    "build_scheduler",
    "stage_target",
    "train",
    "validate",
]
