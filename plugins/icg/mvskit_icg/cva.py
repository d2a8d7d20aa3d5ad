"""``icg.cva``: Cross-View Aggregation of cost volumes across stages.

At a stage with a previous one, the previous stage's view-aggregated correlation volume
``Vc`` :math:`(B, G_c, D_c, h/2, w/2)` and this stage's ``Vf`` :math:`(B, G_f, D_f, h, w)`
are combined into ``N_c + N_f`` cross-view channels (``coarse_channels``,
``fine_channels``; one channel is a :math:`(D_f, h, w)` map, like one correlation group):

1. flatten (G, D) into channels (index ``g D + d``);
2. ``c_up`` = ReLU(BN(ConvTranspose2d(k4, s2, p1, no bias)(Vc))) at (h, w);
3. coarse branch on ``c_up``: CBR 3x3 to ``N_c D_c`` then CBR 1x1 to ``N_c D_f``; fine
   branch on ``Vf``: CBR 3x3 to ``N_f D_f`` then CBR 1x1 to ``N_f D_f`` (``share_branches``:
   the fine branch is the coarse branch's layers, as the official model does at its second
   stage); each branch's output is split into its ``N`` channels (index ``n D_f + d``);
4. stack ``[coarse channels, fine channels, Vf groups]`` ->
   :math:`(B, G_f + N_c + N_f, D_f, h, w)`, flatten, apply a 1x1 conv with bias and reshape
   back.

So the aggregator declares ``G_f + N_c + N_f`` output channels (``G_f + 2`` in the official
model, ``N_c = N_f = 1``). The coarse input is the previous stage's *shared* volume (before
its own cross-view step). At the first stage (no previous stage), and with
``N_c = N_f = 0``, it is the plain group correlation.
"""

from __future__ import annotations

from typing import Literal

import torch
from pydantic import Field
from torch import Tensor, nn

from mvskit.components import CorrelationSettings, GroupCorrelation
from mvskit.kernel.interfaces import PREVIOUS_COST, AggregatedCost, ContextKey, WarpedSources
from mvskit.kernel.records import AggregatorSpec, StageContext
from mvskit.nn import ConvBnReLU2d, DeconvBnReLU2d


def _branch(in_ch: int, hidden: int, out_ch: int) -> nn.Sequential:
    return nn.Sequential(ConvBnReLU2d(in_ch, hidden, 3), ConvBnReLU2d(hidden, out_ch, 1))


class CrossViewAggregation(GroupCorrelation):
    """Group correlation plus cross-stage fusion with the previous stage's cost volume."""

    class Config(CorrelationSettings):
        type: Literal["icg.cva"] = "icg.cva"
        coarse_channels: int = Field(
            1,
            ge=0,
            description="cross-view channels N_c taken from the previous stage's cost volume "
            "(the paper's Num_c)",
        )
        fine_channels: int = Field(
            1,
            ge=0,
            description="cross-view channels N_f taken from this stage's cost volume "
            "(the paper's Num_f)",
        )
        share_branches: bool = Field(
            False, description="use the coarse branch's layers for the fine branch too"
        )

    def __init__(self, config: Config, spec: AggregatorSpec) -> None:
        super().__init__(config, spec)
        n_c, n_f = config.coarse_channels, config.fine_channels
        self.cross_view = spec.previous is not None and n_c + n_f > 0
        self.coarse_channels = n_c if self.cross_view else 0
        self.fine_channels = n_f if self.cross_view else 0
        self.share_branches = config.share_branches
        if config.share_branches and spec.previous is not None and not n_c == n_f >= 1:
            raise ValueError(
                f"share_branches needs a coarse and a fine branch of the same width "
                f"(coarse_channels == fine_channels >= 1), got coarse_channels={n_c} "
                f"and fine_channels={n_f}"
            )
        if not self.cross_view:
            return
        fine_d = spec.num_hypotheses
        fine_ch = self.groups * fine_d
        if n_c:
            previous = spec.previous_cost
            if previous is None:
                raise ValueError(
                    f"coarse_channels={n_c} needs the previous stage's cost volume, but "
                    f"the previous stage's aggregator shares none (set coarse_channels=0)"
                )
            if spec.previous is None or spec.previous.stride != 2 * spec.stride:
                prev = spec.previous.stride if spec.previous is not None else None
                raise ValueError(
                    f"cross-view aggregation upsamples the previous cost volume x2, "
                    f"but the previous stage has stride {prev} and this one "
                    f"{spec.stride}"
                )
            coarse_ch = previous.channels * previous.num_hypotheses
            coarse_d = previous.num_hypotheses
            self.upsample = DeconvBnReLU2d(coarse_ch, coarse_ch, 4, 2, 1)
            self.coarse = _branch(coarse_ch, n_c * coarse_d, n_c * fine_d)
            if config.share_branches and (coarse_ch, coarse_d) != (fine_ch, fine_d):
                raise ValueError(
                    f"share_branches needs equal coarse and fine volumes, got "
                    f"G*D {coarse_ch} vs {fine_ch} and D {coarse_d} vs {fine_d}"
                )
        if n_f and not config.share_branches:
            self.fine = _branch(fine_ch, n_f * fine_d, n_f * fine_d)
        out_ch = self.out_channels * fine_d
        self.output = nn.Conv2d(out_ch, out_ch, 1, bias=True)

    @property
    def requires(self) -> frozenset[ContextKey]:
        """The previous stage's shared cost volume, where a coarse branch reads it."""
        return frozenset({PREVIOUS_COST}) if self.coarse_channels else frozenset()

    @property
    def out_channels(self) -> int:
        return self.groups + self.coarse_channels + self.fine_channels

    #: the sources are read by :meth:`correlate` only, one at a time in inference
    streams_sources = True

    def forward(
        self, ref: Tensor, warped: Tensor | WarpedSources, ctx: StageContext
    ) -> AggregatedCost:
        fused = self.correlate(ref, warped)
        if not self.cross_view:
            return AggregatedCost(volume=fused, shared=fused)
        B, Gf, Df, H, W = fused.shape
        parts = []
        if self.coarse_channels:
            assert ctx.previous is not None and ctx.previous.cost is not None
            coarse = ctx.previous.cost
            c_up = self.upsample(coarse.reshape(B, -1, *coarse.shape[-2:]))[..., :H, :W]
            parts.append(self.coarse(c_up).view(B, self.coarse_channels, Df, H, W))
        if self.fine_channels:
            fine_branch = self.coarse if self.share_branches else self.fine
            f2f = fine_branch(fused.reshape(B, Gf * Df, H, W))
            parts.append(f2f.view(B, self.fine_channels, Df, H, W))
        stacked = torch.cat((*parts, fused), dim=1)
        G = self.out_channels
        out = self.output(stacked.reshape(B, G * Df, H, W))
        return AggregatedCost(volume=out.view(B, G, Df, H, W), shared=fused)
