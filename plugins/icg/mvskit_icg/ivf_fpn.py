"""``icg.ivf_fpn``: the FPN with Intra-View Fusion on its lateral branches.

Intra-View Fusion is coordinate attention (Hou et al., 2021): for a lateral map ``x`` of
``C`` channels, the row means and column means are concatenated, reduced by a 1x1 conv
with bias to ``m`` channels, batch-normalised and passed through h-swish, split back, and
turned by two 1x1 convs with bias and a sigmoid into per-row and per-column gates;
``out = x * a_w * a_h`` with no residual. It is applied to the three lateral branches of
the pyramid (strides 4, 2, 1), not to the coarsest level. ``timm``'s ``CoordAttn`` with
``rd_channels=m``, ``bias=True`` and ``act_layer=nn.Hardswish`` is exactly this block.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import torch
from pydantic import Field
from timm.layers.coord_attn import CoordAttn
from torch import Tensor, nn

from mvskit.components import FPN
from mvskit.kernel.config import ComponentConfig


class IntraViewFusion(CoordAttn):
    """timm's ``CoordAttn`` configured as Intra-View Fusion.

    Without autograd (inference) the gates are applied to the input in place, which keeps
    one full-size map alive instead of three at the finest pyramid level; with autograd it
    is timm's forward unchanged.
    """

    def __init__(self, channels: int, reduced: int) -> None:
        super().__init__(
            channels,
            rd_channels=reduced,
            bias=True,
            act_layer=nn.Hardswish,
            norm_layer=nn.BatchNorm2d,
            gate_layer="sigmoid",
            has_skip=False,
        )

    def gates(self, row_means: Tensor, col_means: Tensor) -> tuple[Tensor, Tensor]:
        """``(a_h, a_w)`` from the row means :math:`(N, C, H, 1)` and column means
        :math:`(N, C, 1, W)` of the input."""
        H = row_means.shape[2]
        y = torch.cat([row_means, col_means.transpose(-1, -2)], 2)
        y = self.act(self.bn1(self.conv1(y)))
        y_h, y_w = torch.split(y, [H, y.shape[2] - H], dim=2)
        return self.gate(self.conv_h(y_h)), self.gate(self.conv_w(y_w.transpose(-1, -2)))

    def forward(self, x: Tensor) -> Tensor:
        if torch.is_grad_enabled():
            return super().forward(x)
        a_h, a_w = self.gates(x.mean(3, keepdim=True), x.mean(2, keepdim=True))
        return x.mul_(a_w).mul_(a_h)

    def accumulate(self, top: Tensor, inner: nn.Module, skip: Tensor) -> Tensor:
        """``top + self(inner(skip))`` in place (inference), for the 1x1 ``inner`` conv of
        the pyramid: the pooled means of ``inner(skip)`` are ``inner`` of the means of
        ``skip`` (an affine map commutes with averaging), so the wide map is never
        pooled."""
        a_h, a_w = self.gates(inner(skip.mean(3, keepdim=True)), inner(skip.mean(2, keepdim=True)))
        x = inner(skip).mul_(a_w)
        return top.addcmul_(x, a_h)


def intra_view_fusion(channels: int, reduced: int) -> nn.Module:
    """The Intra-View Fusion block on ``channels`` channels with bottleneck ``reduced``."""
    return IntraViewFusion(channels, reduced)


class IntraViewFusionFPN(FPN):
    """FPN whose lateral branches pass through Intra-View Fusion (coordinate attention)."""

    class Config(ComponentConfig):
        type: Literal["icg.ivf_fpn"] = "icg.ivf_fpn"
        base_channels: int = Field(8, ge=1, description="width b of the finest level")
        reduction: int = Field(
            32,
            ge=1,
            description="attention bottleneck is "
            "max(min_reduced_channels, 8b / reduction) channels",
        )
        min_reduced_channels: int = Field(8, ge=1)

    def lateral_factory(self, config: ComponentConfig) -> Callable[[int], nn.Module]:
        assert isinstance(config, IntraViewFusionFPN.Config)

        def make(channels: int) -> nn.Module:
            reduced = max(config.min_reduced_channels, channels // config.reduction)
            return intra_view_fusion(channels, reduced)

        return make
