"""``baselines.smooth_l1``: CasMVSNet's depth regression loss.

Per stage, the smooth-L1 (Huber with ``beta``) distance between the stage depth and the
ground truth at the stage's pixels (``mvskit.losses.targets``), averaged over the
batch's valid pixels (0 for a stage without any), weighted by ``stage_weights`` (the
official three-stage recipe: 0.5, 1, 2) and summed. It needs a differentiable depth head
(``head: soft_argmax``): with winner-take-all the depth is a gathered hypothesis and no
gradient reaches the network, which the loss reports as an error in training.
"""

from __future__ import annotations

from typing import Literal

import torch.nn.functional as F
from pydantic import Field
from torch import Tensor

from mvskit.kernel.records import MVSBatch, StageOutput
from mvskit.losses.stage import StageLoss, StageLossConfig
from mvskit.losses.targets import StageTarget


class SmoothL1DepthLoss(StageLoss):
    """Smooth-L1 distance of each stage's depth to the ground truth."""

    class Config(StageLossConfig):
        type: Literal["baselines.smooth_l1"] = "baselines.smooth_l1"
        beta: float = Field(1.0, gt=0, description="where the loss turns from L2 to L1")

    config: Config

    def stage_term(
        self, s: int, stage: StageOutput, target: StageTarget, batch: MVSBatch
    ) -> tuple[Tensor, dict[str, Tensor]]:
        if stage.prob.requires_grad and not stage.depth.requires_grad:
            raise ValueError(
                f"{self.component_name()}: stage {s} depth carries no gradient; "
                f"regressing depth needs model.head: soft_argmax"
            )
        valid = target.mask
        if bool(valid.any()):
            loss = F.smooth_l1_loss(stage.depth[valid], target.depth[valid], beta=self.config.beta)
        else:
            loss = stage.depth.sum() * 0
        return loss, {f"smooth_l1/stage{s}": loss.detach()}
