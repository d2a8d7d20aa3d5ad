"""``baselines.smooth_l1``: CasMVSNet's depth regression loss.

Per stage, the smooth-L1 (Huber with ``beta``) distance between the stage depth and the
ground truth at the stage's pixels (``mvskit.training.targets``), averaged over the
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

from mvskit.config import ComponentConfig
from mvskit.interfaces import Loss, LossOutput
from mvskit.records import MVSBatch, MVSOutput
from mvskit.training.targets import stage_target
from mvskit_baselines.stage_weights import stage_weights


class SmoothL1DepthLoss(Loss):
    """Smooth-L1 distance of each stage's depth to the ground truth."""

    class Config(ComponentConfig):
        type: Literal["baselines.smooth_l1"] = "baselines.smooth_l1"
        stage_weights: list[float] | float = Field(
            1.0, description="weight of each stage's term (one value, or one per stage)"
        )
        beta: float = Field(1.0, gt=0, description="where the loss turns from L2 to L1")

    def __init__(self, config: Config, num_stages: int) -> None:
        super().__init__(config, num_stages)
        self.weights = stage_weights(config.stage_weights, num_stages, config.type)
        self.beta = config.beta

    def forward(self, output: MVSOutput, batch: MVSBatch) -> LossOutput:
        if len(output.stages) != self.num_stages:
            raise ValueError(
                f"{self.component_name()} was built for {self.num_stages} stages, "
                f"the output has {len(output.stages)}"
            )
        total: Tensor | None = None
        terms: dict[str, Tensor] = {}
        for s, (stage, weight) in enumerate(zip(output.stages, self.weights), start=1):
            target = stage_target(batch, stage)
            if stage.prob.requires_grad and not stage.depth.requires_grad:
                raise ValueError(
                    f"{self.component_name()}: stage {s} depth carries no gradient; "
                    f"regressing depth needs model.head: soft_argmax"
                )
            valid = target.mask
            if bool(valid.any()):
                loss = F.smooth_l1_loss(stage.depth[valid], target.depth[valid], beta=self.beta)
            else:
                loss = stage.depth.sum() * 0
            terms[f"smooth_l1/stage{s}"] = loss.detach()
            total = weight * loss if total is None else total + weight * loss
        assert total is not None
        return LossOutput(total=total, terms=terms)
