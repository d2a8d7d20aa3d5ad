"""``baselines.geomvsnet_loss``: GeoMVSNet's pixel-wise (PW) plus depth-distribution
similarity (DDS) loss.

Per stage, with the ground truth at the stage's pixels (``mvskit.losses.targets``) and
``valid`` its mask:

- **PW**: cross entropy ``-log(p + 1e-12)`` of the hypothesis nearest the ground truth in
  depth (first index on ties); per sample the sum over valid pixels divided by
  ``count + 1e-12``, then the batch mean;
- **DDS** on the stage's ``extras["depth_filtered"]`` (from ``baselines.geo_aggregator``):
  with ``p = filtered * 128 / (far - near)`` and ``q = gt * 128 / (far - near)`` (per
  sample range), ``bins + 1`` edges ``linspace(lo, hi)`` where ``lo = min(min gt, mean(f)
  - 3 std(f))`` and ``hi = max(max gt, mean(f) + 3 std(f))`` over the whole batch
  (invalid ground truth included, ``std`` unbiased); for each bin ``[e_i, e_{i+1})`` of the
  raw ground truth holding valid pixels, ``log(kl_div(log p - log q, p, 'batchmean'))``,
  which equals ``log(mean(p log q))``; DDS is the sum over those bins. It carries no
  gradient (the filtered depth comes from a winner-take-all depth);
- stage term ``pw_weight * PW + dds_weight * DDS`` (0.8 and 0.2), weighted by
  ``stage_weights`` and summed.
"""

from __future__ import annotations

from typing import Literal

import torch
import torch.nn.functional as F
from pydantic import Field
from torch import Tensor

from mvskit.kernel.records import MVSBatch, StageOutput
from mvskit.losses.stage import StageLoss, StageLossConfig
from mvskit.losses.targets import StageTarget


def pixel_wise_loss(prob: Tensor, hypotheses: Tensor, gt: Tensor, valid: Tensor) -> Tensor:
    """Batch mean of the per-sample masked cross entropy (``prob``, ``hypotheses``
    :math:`(B, D, h, w)`; ``gt``, ``valid`` :math:`(B, h, w)`)."""
    with torch.no_grad():
        index = (hypotheses - gt.unsqueeze(1)).abs().argmin(dim=1, keepdim=True)
    ce = -torch.log(torch.gather(prob, 1, index).squeeze(1) + 1e-12)
    weight = valid.to(ce.dtype)
    per_sample = (ce * weight).sum(dim=(1, 2)) / (weight.sum(dim=(1, 2)) + 1e-12)
    return per_sample.mean()


@torch.no_grad()
def depth_distribution_similarity(
    filtered: Tensor, gt: Tensor, valid: Tensor, depth_range: Tensor, bins: int
) -> Tensor:
    """The DDS term (a scalar without gradient); ``filtered``, ``gt``, ``valid``
    :math:`(B, h, w)`, ``depth_range`` :math:`(B, 2)`."""
    scale = (128.0 / (depth_range[:, 1] - depth_range[:, 0])).view(-1, 1, 1)
    p_all, q_all = filtered * scale, gt * scale
    spread = 3.0 * filtered.std()
    lo = torch.minimum(gt.min(), filtered.mean() - spread)
    hi = torch.maximum(gt.max(), filtered.mean() + spread)
    edges = torch.linspace(lo, hi, bins + 1, dtype=gt.dtype, device=gt.device)
    total = filtered.new_zeros(())
    for i in range(bins):
        inside = valid & (gt >= edges[i]) & (gt < edges[i + 1])
        if bool(inside.any()):
            p, q = p_all[inside], q_all[inside]
            kl = F.kl_div(torch.log(p) - torch.log(q), p, reduction="batchmean")
            total = total + torch.log(kl)
    return total


class GeoMVSNetLoss(StageLoss):
    """Pixel-wise cross entropy plus the depth-distribution similarity term."""

    class Config(StageLossConfig):
        type: Literal["baselines.geomvsnet_loss"] = "baselines.geomvsnet_loss"
        pw_weight: float = Field(0.8, ge=0, description="weight of the pixel-wise term")
        dds_weight: float = Field(0.2, ge=0, description="weight of the DDS term")
        bins: int = Field(47, ge=1, description="DDS depth bins (bins + 1 edges)")

    def __init__(self, config: Config, num_stages: int) -> None:
        super().__init__(config, num_stages)
        self.pw_weight, self.dds_weight, self.bins = (
            config.pw_weight,
            config.dds_weight,
            config.bins,
        )

    def stage_term(
        self, s: int, stage: StageOutput, target: StageTarget, batch: MVSBatch
    ) -> tuple[Tensor, dict[str, Tensor]]:
        pw = pixel_wise_loss(stage.prob, stage.hypotheses, target.depth, target.mask)
        parts = {f"pw/stage{s}": pw.detach()}
        if not self.dds_weight:
            return self.pw_weight * pw, parts
        if "depth_filtered" not in stage.extras:
            raise ValueError(
                f"{self.component_name()}: stage {s} has no extras['depth_filtered'] for the "
                f"DDS term (baselines.geo_aggregator with filter_rho provides it); use "
                f"another aggregator with dds_weight: 0"
            )
        dds = depth_distribution_similarity(
            stage.extras["depth_filtered"], target.depth, target.mask, batch.depth_range, self.bins
        )
        parts[f"dds/stage{s}"] = dds
        return self.pw_weight * pw + self.dds_weight * dds, parts
