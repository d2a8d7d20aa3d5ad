"""FeatureExtractor: images to one feature map per cascade stage."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

from torch import Tensor

from mvskit.kernel.interfaces.component import ComponentKind
from mvskit.kernel.interfaces.module import StagesModule
from mvskit.kernel.records import FeatureInfo
from mvskit.kernel.settings import ComponentConfig


class FeatureExtractor(StagesModule, ABC):
    """Extracts per-stage features from a batch of images.

    Construction: ``Extractor(config, num_stages)``. After construction
    :attr:`feature_info` lists, coarse to fine, the channels and stride of each stage's
    output; assembly sizes every later component from it.

    Contract of :meth:`forward`:
        images :math:`(N, 3, H, W)` with ``H`` and ``W`` multiples of :attr:`size_multiple`
        -> list of ``num_stages`` tensors :math:`(N, C_s, H / stride_s, W / stride_s)`,
        coarse to fine. ``N`` is any number of images (the network passes views flattened
        into the batch); each image's features depend on that image alone in eval mode.
    """

    kind: ClassVar[ComponentKind] = ComponentKind.FEATURE_EXTRACTOR
    #: how many stages the extractor produces when that number is fixed (``None``: any)
    produces_stages: ClassVar[int | None] = None

    def __init__(self, config: ComponentConfig, num_stages: int) -> None:
        super().__init__(config, num_stages)
        fixed = self.produces_stages
        if fixed is not None and num_stages != fixed:
            raise ValueError(f"{config.type} produces {fixed} stages, the network has {num_stages}")

    @property
    @abstractmethod
    def feature_info(self) -> list[FeatureInfo]:
        """One entry per stage, coarse to fine."""

    @property
    def size_multiple(self) -> int:
        """Input sizes must be multiples of this (default: the coarsest stride)."""
        return max(info.stride for info in self.feature_info)

    @abstractmethod
    def forward(self, images: Tensor) -> list[Tensor]: ...
