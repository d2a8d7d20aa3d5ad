"""``icg.cross_entropy``: pixel-wise cross entropy over the depth hypotheses of every stage.

The official ICG-MVSNet objective (``MVS4net_loss``), per stage with its ground truth at
the stage's pixels (``mvskit.losses.targets``):

- the target index is the hypothesis nearest the ground truth in *depth* (even for
  inverse-depth samplers); ground truth outside the hypotheses is not masked, it picks
  the nearest end;
- cross entropy ``-log(p_target + eps)`` with probabilities at or below 0 set to 0;
- per sample the mean over valid pixels (``sum / (count + eps)``), then the mean over
  the batch;
- total = sum of the stages weighted by ``stage_weights``.

Gradients reach the network only through the probabilities: hypotheses and the target
index carry none. The fraction of valid pixels whose ground truth lies outside half a
hypothesis spacing of every plane (in inverse depth) is logged, never optimised.
"""

from __future__ import annotations

from typing import Literal

import torch
from pydantic import Field
from torch import Tensor

from mvskit.kernel.records import MVSBatch, StageOutput
from mvskit.losses.stage import StageLoss, StageLossConfig
from mvskit.losses.targets import StageTarget


class HypothesisCrossEntropy(StageLoss):
    """Cross entropy of the hypothesis nearest the ground truth, summed over stages."""

    class Config(StageLossConfig):
        type: Literal["icg.cross_entropy"] = "icg.cross_entropy"
        eps: float = Field(1e-6, gt=0, description="added to p and to the valid-pixel count")

    def __init__(self, config: Config, num_stages: int) -> None:
        super().__init__(config, num_stages)
        self.eps = config.eps

    def stage_term(
        self, s: int, stage: StageOutput, target: StageTarget, batch: MVSBatch
    ) -> tuple[Tensor, dict[str, Tensor]]:
        ce = self.stage_loss(stage.prob, stage.hypotheses, target.depth, target.mask)
        parts = {
            f"ce/stage{s}": ce.detach(),
            f"range_err/stage{s}": out_of_range_ratio(
                stage.hypotheses.detach(), target.depth, target.mask
            ),
        }
        return ce, parts

    def stage_loss(self, prob: Tensor, hypotheses: Tensor, gt: Tensor, valid: Tensor) -> Tensor:
        """Batch mean of the per-sample masked cross entropy.

        Args:
            prob: :math:`(B, D, h, w)` probabilities.
            hypotheses: :math:`(B, D, h, w)` depths of the hypotheses.
            gt: :math:`(B, h, w)` ground-truth depth.
            valid: :math:`(B, h, w)` boolean mask.
        """
        prob = prob.float()
        with torch.no_grad():
            index = (hypotheses.float() - gt.float().unsqueeze(1)).abs().argmin(dim=1, keepdim=True)
        p = torch.gather(prob.clamp(min=0), 1, index).squeeze(1)
        ce = -torch.log(p + self.eps)
        valid = valid.to(ce.dtype)
        per_sample = (ce * valid).sum(dim=(1, 2)) / (valid.sum(dim=(1, 2)) + self.eps)
        return per_sample.mean()


@torch.no_grad()
def out_of_range_ratio(hypotheses: Tensor, gt: Tensor, valid: Tensor) -> Tensor:
    """Fraction of valid pixels whose inverse ground truth is farther than half the
    inverse spacing of planes 0 and 1 from every hypothesis (a logged diagnostic)."""
    inv_h = 1.0 / hypotheses.float()
    inv_gt = 1.0 / gt.float().clamp(min=1e-12)
    half = 0.5 * (inv_h[:, 1:2] - inv_h[:, 0:1]).abs()
    hit = ((inv_h - inv_gt.unsqueeze(1)).abs() <= half).any(dim=1)
    valid = valid.bool()
    count = valid.sum().clamp(min=1)
    return ((~hit) & valid).sum().float() / count
