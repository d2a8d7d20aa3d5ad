"""``mvskit.fpn``: the plain four-level feature pyramid (MVSTER's feature network)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

from pydantic import Field
from torch import Tensor, nn

from mvskit.kernel.interfaces.feature_extractor import FeatureExtractor
from mvskit.kernel.records import FeatureInfo
from mvskit.kernel.settings import ComponentConfig
from mvskit.nn.fpn import FPN4


class FPNSettings(ComponentConfig):
    """The width of a four-level FPN (8b, 4b, 2b, b channels); the config of every feature
    extractor built on :class:`~mvskit.nn.FPN4` extends it."""

    base_channels: int = Field(8, ge=1, description="width b of the finest level")


class FPN(FeatureExtractor):
    """Four-level FPN: 8b, 4b, 2b, b channels at strides 8, 4, 2, 1 (see mvskit.nn.fpn)."""

    produces_stages = 4

    class Config(FPNSettings):
        type: Literal["mvskit.fpn"] = "mvskit.fpn"

    def __init__(self, config: Config, num_stages: int) -> None:
        super().__init__(config, num_stages)
        self.fpn = FPN4(config.base_channels, self.lateral_factory(config))

    def lateral_factory(self, config: ComponentConfig) -> Callable[[int], nn.Module] | None:
        """Builds the block applied to each lateral branch from its channel count
        (``None``: identity). Subclasses override this to add lateral attention."""
        return None

    @property
    def feature_info(self) -> list[FeatureInfo]:
        return [FeatureInfo(c, s) for c, s in zip(self.fpn.channels, self.fpn.strides)]

    def forward(self, images: Tensor) -> list[Tensor]:
        return self.fpn(images)
