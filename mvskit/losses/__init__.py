"""Training objectives: the per-stage loss base class and ground truth at stage resolution.

Part of the public plugin API: a plugin's loss subclasses :class:`StageLoss` and reads its
targets through :func:`stage_target`.
"""

from mvskit.losses.stage import StageLoss, StageLossConfig
from mvskit.losses.targets import StageTarget, stage_stride, stage_target

__all__ = ["StageLoss", "StageLossConfig", "StageTarget", "stage_stride", "stage_target"]
