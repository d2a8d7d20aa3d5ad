"""``icg.cva``: Cross-View Aggregation of cost volumes across stages.

At a stage with a previous one, the previous stage's view-aggregated correlation volume
``Vc`` :math:`(B, G_c, D_c, h/2, w/2)` and this stage's ``Vf`` :math:`(B, G_f, D_f, h, w)`
are combined:

1. flatten (G, D) into channels (index ``g D + d``);
2. ``c_up`` = ReLU(BN(ConvTranspose2d(k4, s2, p1, no bias)(Vc))) at (h, w);
3. coarse branch on ``c_up``: CBR 3x3 to ``D_c`` then CBR 1x1 to ``D_f``; fine branch on
   ``Vf``: CBR 3x3 to ``D_f`` then CBR 1x1 to ``D_f`` (``share_branches``: the fine branch
   is the coarse branch's layers, as the official model does at its second stage);
4. stack ``[coarse, fine, Vf groups]`` -> :math:`(B, G_f + 2, D_f, h, w)`, flatten, apply a
   1x1 conv with bias and reshape back.

So the aggregator declares ``G_f + 2`` output channels. The coarse input is the previous
stage's *shared* volume (before its own cross-view step). At the first stage (no previous
cost) it is the plain group correlation.
"""

from __future__ import annotations

from typing import Literal

import torch
from pydantic import Field
from torch import Tensor, nn

from mvskit.components import GroupCorrelation
from mvskit.kernel.config import ComponentConfig
from mvskit.kernel.interfaces import AggregatedCost
from mvskit.kernel.records import StageContext, StageSpec
from mvskit.nn import ConvBnReLU2d, DeconvBnReLU2d


class CrossViewAggregation(GroupCorrelation):
    """Group correlation plus cross-stage fusion with the previous stage's cost volume."""

    class Config(ComponentConfig):
        type: Literal["icg.cva"] = "icg.cva"
        groups: int = Field(8, ge=1, description="correlation groups G (must divide C)")
        temperature: float = Field(2.0, gt=0, description="view-weight softmax temperature")
        share_branches: bool = Field(
            False, description="use the coarse branch's layers for the fine branch too"
        )

    def __init__(self, config: Config, spec: StageSpec) -> None:
        super().__init__(config, spec)  # type: ignore[arg-type]
        self.cross_view = spec.previous_cost is not None
        self.share_branches = config.share_branches
        if spec.previous_cost is None:
            return
        if spec.previous is None or spec.previous.stride != 2 * spec.stride:
            prev = spec.previous.stride if spec.previous is not None else None
            raise ValueError(
                f"cross-view aggregation upsamples the previous cost volume x2, "
                f"but the previous stage has stride {prev} and this one "
                f"{spec.stride}"
            )
        coarse_ch = spec.previous_cost.channels * spec.previous_cost.num_hypotheses
        coarse_d = spec.previous_cost.num_hypotheses
        fine_d = spec.num_hypotheses
        fine_ch = self.groups * fine_d
        self.upsample = DeconvBnReLU2d(coarse_ch, coarse_ch, 4, 2, 1)
        self.coarse = nn.Sequential(
            ConvBnReLU2d(coarse_ch, coarse_d, 3), ConvBnReLU2d(coarse_d, fine_d, 1)
        )
        if config.share_branches:
            if (coarse_ch, coarse_d) != (fine_ch, fine_d):
                raise ValueError(
                    f"share_branches needs equal coarse and fine volumes, got "
                    f"G*D {coarse_ch} vs {fine_ch} and D {coarse_d} vs {fine_d}"
                )
        else:
            self.fine = nn.Sequential(
                ConvBnReLU2d(fine_ch, fine_d, 3), ConvBnReLU2d(fine_d, fine_d, 1)
            )
        out_ch = (self.groups + 2) * fine_d
        self.output = nn.Conv2d(out_ch, out_ch, 1, bias=True)
        self.requires = frozenset({"previous.cost"})

    @property
    def out_channels(self) -> int:
        return self.groups + 2 if self.cross_view else self.groups

    def forward(self, ref: Tensor, warped: Tensor, ctx: StageContext) -> AggregatedCost:
        fused = self.correlate(ref, warped)
        if not self.cross_view:
            return AggregatedCost(volume=fused, shared=fused)
        assert ctx.previous is not None and ctx.previous.cost is not None
        coarse = ctx.previous.cost
        B, Gf, Df, H, W = fused.shape
        c_up = self.upsample(coarse.reshape(B, -1, *coarse.shape[-2:]))[..., :H, :W]
        c2f = self.coarse(c_up)
        fine_branch = self.coarse if self.share_branches else self.fine
        f2f = fine_branch(fused.reshape(B, Gf * Df, H, W))
        stacked = torch.cat((c2f.unsqueeze(1), f2f.unsqueeze(1), fused), dim=1)
        out = self.output(stacked.reshape(B, (Gf + 2) * Df, H, W))
        return AggregatedCost(volume=out.view(B, Gf + 2, Df, H, W), shared=fused)
