"""``baselines.geo_dual_fpn``: GeoMVSNet's two feature pyramids.

Two :class:`mvskit.nn.FPN4` of the same widths with separate weights: the first stage
(stride 8) takes the ``coarse`` pyramid's stride-8 output, stages 2-4 (strides 4, 2, 1)
take the ``fine`` pyramid's outputs. Only what is used is computed (the coarse pyramid's
top-down path is skipped), but both pyramids keep all their layers, so official
checkpoints load and the parameter count matches; the unused layers (``fine.out1``, the
coarse top-down convs) receive no gradient in training.
"""

from __future__ import annotations

from typing import Literal

from torch import Tensor

from mvskit.components import FPNSettings
from mvskit.kernel.interfaces import FeatureExtractor
from mvskit.kernel.records import FeatureInfo
from mvskit.nn import FPN4


class DualFPN(FeatureExtractor):
    """A coarse FPN for stride 8 and a fine FPN for strides 4, 2, 1 (8b, 4b, 2b, b channels)."""

    class Config(FPNSettings):
        type: Literal["baselines.geo_dual_fpn"] = "baselines.geo_dual_fpn"

    produces_stages = 4

    def __init__(self, config: Config, num_stages: int) -> None:
        super().__init__(config, num_stages)
        self.coarse = FPN4(config.base_channels)
        self.fine = FPN4(config.base_channels)

    @property
    def feature_info(self) -> list[FeatureInfo]:
        return [FeatureInfo(c, s) for c, s in zip(self.fine.channels, self.fine.strides)]

    def forward(self, images: Tensor) -> list[Tensor]:
        c = self.coarse
        coarsest = c.out1(c.conv3(c.conv2(c.conv1(c.conv0(images)))))
        return [coarsest, *self.fine(images)[1:]]
