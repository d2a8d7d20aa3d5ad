"""``baselines.geo_reg2d``: GeoMVSNet's regularizer with a probability-volume prior.

The prior is the previous stage's probability volume :math:`(B, D', h/2, w/2)` upsampled
bilinearly (``align_corners=False``) to the stage size and, when ``D'`` differs from this
stage's ``D``, max-pooled along D onto ``D`` planes (adaptive windows: for ``D' = 2 D``
the official pairs (0, 1), (2, 3), ...). The network is :mod:`.regnet`. The previous
probabilities are taken from :attr:`StageContext.previous`, which the cascade detaches (the
official training lets gradients flow back through the prior).
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

import torch.nn.functional as F
from pydantic import Field
from torch import Tensor

from mvskit.kernel.config import ComponentConfig
from mvskit.kernel.interfaces import PREVIOUS_PROB, ContextKey, Regularizer
from mvskit.kernel.records import RegularizerSpec, StageContext
from mvskit_baselines.geomvsnet.regnet import GeoRegNet


class GeoReg2d(Regularizer):
    """(1,k,k) residual U-Net whose encoder blocks see the previous stage's probabilities."""

    class Config(ComponentConfig):
        type: Literal["baselines.geo_reg2d"] = "baselines.geo_reg2d"
        base_channels: int = Field(8, ge=1, description="width of the first level (doubles 5x)")
        prior: bool | None = Field(
            None,
            description="use the previous stage's probability volume as prior; "
            "null: wherever a previous stage exists",
        )

    #: A narrow instance for the conformance suite (float64 gradcheck).
    test_config: ClassVar[dict[str, Any]] = {"base_channels": 2}

    def __init__(self, config: Config, spec: RegularizerSpec) -> None:
        super().__init__(config, spec)
        self.uses_prior = config.prior if config.prior is not None else not spec.is_first
        self.net = GeoRegNet(spec.cost_channels, config.base_channels, self.uses_prior)

    @property
    def requires(self) -> frozenset[ContextKey]:
        return frozenset({PREVIOUS_PROB}) if self.uses_prior else frozenset()

    @property
    def size_multiple(self) -> int:
        return GeoRegNet.size_multiple

    def upsampled_prior(self, cost: Tensor, ctx: StageContext) -> Tensor:
        """The previous probabilities at this stage's size, :math:`(B, 1, D', h, w)`."""
        assert ctx.previous is not None
        prob = ctx.previous.prob.to(cost.dtype)
        size = cost.shape[-2:]
        return F.interpolate(prob, size=size, mode="bilinear", align_corners=False).unsqueeze(1)

    def prior(self, cost: Tensor, ctx: StageContext) -> Tensor:
        """The prior :math:`(B, 1, D, h, w)`: :meth:`upsampled_prior` pooled onto D planes."""
        up = self.upsampled_prior(cost, ctx)
        if up.shape[2] != cost.shape[2]:
            up = F.adaptive_max_pool3d(up, tuple(cost.shape[2:]))
        return up

    def forward(self, cost: Tensor, ctx: StageContext) -> Tensor:
        return self.net(cost, self.prior(cost, ctx) if self.uses_prior else None)
