"""Fuser: per-view depth maps of one scene to a point cloud."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import ClassVar

from torch import Tensor

from mvskit.config.component import ComponentConfig
from mvskit.interfaces.component import Component, ComponentKind


@dataclass
class FusionView:
    """One view of a scene as fusion sees it.

    Attributes:
        depth: :math:`(H, W)` z-depth (0 or non-finite where unknown).
        confidence: :math:`(H, W)` confidence of the final stage.
        image: :math:`(H, W, 3)` uint8 RGB, the colours of the points.
        K: :math:`(3, 3)` intrinsics of the depth map's resolution.
        cam_from_world: :math:`(4, 4)`.
        sources: indices (into the scene's view list) of the views to check against,
            in pair-file order.
        stage_confidences: optional :math:`(S, H, W)` confidence of every stage, upsampled
            to the depth map's resolution (some fusers combine them).
    """

    depth: Tensor
    confidence: Tensor
    image: Tensor
    K: Tensor
    cam_from_world: Tensor
    sources: list[int] = field(default_factory=list)
    stage_confidences: Tensor | None = None


@dataclass
class PointCloud:
    """Fused points: ``xyz`` :math:`(N, 3)` float32 world coordinates, ``rgb`` :math:`(N, 3)`
    uint8, ``view`` :math:`(N,)` the reference view each point came from."""

    xyz: Tensor
    rgb: Tensor
    view: Tensor

    def __len__(self) -> int:
        return int(self.xyz.shape[0])


class Fuser(Component, ABC):
    """Fuses a scene's depth maps. Construction: ``Fuser(config)``."""

    kind: ClassVar[ComponentKind] = ComponentKind.FUSER

    def __init__(self, config: ComponentConfig) -> None:
        self.config = config

    @abstractmethod
    def fuse(self, views: Sequence[FusionView]) -> PointCloud:
        """Fuses every view of ``views`` (each in turn the reference) into one cloud."""
