"""Fuser: per-view depth maps of one scene to a point cloud.

Convention: ``K`` in pixels of the depth map, ``cam_from_world`` world to camera with
OpenCV axes, depth is z-depth in the dataset's unit, integer pixel coordinates are pixel
centres. Points are world coordinates in the same unit.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import ClassVar

import torch
from torch import Tensor

from mvskit.kernel.interfaces.component import Component, ComponentKind
from mvskit.kernel.settings import ComponentConfig


@dataclass
class FusionView:
    """One view of a scene as fusion sees it.

    Attributes:
        depth: :math:`(H, W)` z-depth (0 or non-finite where unknown).
        confidence: :math:`(H, W)` confidence of the final stage (or whatever the scene's
            writer saved as "the" confidence, e.g. a product of stages).
        image: :math:`(H, W, 3)` uint8 RGB, the colours of the points.
        K: :math:`(3, 3)` intrinsics of the depth map's resolution.
        cam_from_world: :math:`(4, 4)`.
        sources: indices (into the scene's view list) of the views to check against,
            in pair-file order.
        stage_confidences: optional :math:`(S, H, W)` confidence of every stage, upsampled
            to the depth map's resolution (some fusers combine them).
        name: optional identifier (e.g. the view id of the files it came from).
    """

    depth: Tensor
    confidence: Tensor
    image: Tensor
    K: Tensor
    cam_from_world: Tensor
    sources: list[int] = field(default_factory=list)
    stage_confidences: Tensor | None = None
    name: str | None = None

    def check(self, where: str = "view") -> None:
        """Raises ``ValueError`` naming the field when a shape or dtype is off."""
        if self.depth.dim() != 2:
            raise ValueError(f"{where}.depth: expected shape (H, W), got {tuple(self.depth.shape)}")
        H, W = self.depth.shape
        expect = {
            "confidence": (self.confidence, (H, W)),
            "image": (self.image, (H, W, 3)),
            "K": (self.K, (3, 3)),
            "cam_from_world": (self.cam_from_world, (4, 4)),
        }
        for key, (value, shape) in expect.items():
            if tuple(value.shape) != shape:
                raise ValueError(
                    f"{where}.{key}: expected shape {shape} (the depth map is {H}x{W}), "
                    f"got {tuple(value.shape)}"
                )
        if self.image.dtype != torch.uint8:
            raise ValueError(f"{where}.image: expected uint8 RGB, got {self.image.dtype}")
        sc = self.stage_confidences
        if sc is not None and (sc.dim() != 3 or tuple(sc.shape[1:]) != (H, W)):
            raise ValueError(
                f"{where}.stage_confidences: expected shape (S, {H}, {W}), got {tuple(sc.shape)}"
            )


@dataclass
class PointCloud:
    """Fused points: ``xyz`` :math:`(N, 3)` float32 world coordinates, ``rgb`` :math:`(N, 3)`
    uint8, ``view`` :math:`(N,)` int64, the reference view each point came from."""

    xyz: Tensor
    rgb: Tensor
    view: Tensor

    def __len__(self) -> int:
        return int(self.xyz.shape[0])

    @classmethod
    def empty(cls, device: torch.device | str | None = None) -> PointCloud:
        return cls(
            torch.zeros(0, 3, dtype=torch.float32, device=device),
            torch.zeros(0, 3, dtype=torch.uint8, device=device),
            torch.zeros(0, dtype=torch.int64, device=device),
        )

    @classmethod
    def cat(cls, clouds: Iterable[PointCloud]) -> PointCloud:
        """Concatenates clouds (on the CPU), keeping their order."""
        parts = [c.cpu() for c in clouds]
        if not parts:
            return cls.empty()
        return cls(
            torch.cat([c.xyz for c in parts]),
            torch.cat([c.rgb for c in parts]),
            torch.cat([c.view for c in parts]),
        )

    def cpu(self) -> PointCloud:
        return PointCloud(self.xyz.cpu(), self.rgb.cpu(), self.view.cpu())


@dataclass
class ViewFusion:
    """The fusion of one reference view.

    Attributes:
        ref: index of the reference view in the scene's view list.
        points: its points, in row-major pixel order.
        photo_mask, geo_mask, final_mask: :math:`(H, W)` bool; the final mask selects the
            pixels that became points (photometric and geometric).
        pass_level: optional :math:`(H, W)` uint8, the first consistency level at which
            each pixel passed (fusers with levels; the number of levels where none).
    """

    ref: int
    points: PointCloud
    photo_mask: Tensor
    geo_mask: Tensor
    final_mask: Tensor
    pass_level: Tensor | None = None


class Fuser(Component, ABC):
    """Fuses a scene's depth maps. Construction: ``Fuser(config, device=None)``.

    Subclasses implement :meth:`fuse_reference`; :meth:`iter_fuse` streams over reference
    views (one view's working set in memory at a time) and :meth:`fuse` collects the
    whole cloud. Progress display and file writing belong to the caller
    (:func:`mvskit.fusion.fuse_to_ply`).
    """

    kind: ClassVar[ComponentKind] = ComponentKind.FUSER

    def __init__(self, config: ComponentConfig, device: torch.device | str | None = None) -> None:
        self.config = config
        self.device = torch.device(device) if device is not None else torch.device("cpu")

    def to(self, device: torch.device | str) -> Fuser:
        self.device = torch.device(device)
        return self

    def for_scene(self, name: str) -> Fuser:
        """The fuser to use on the scene called ``name`` (a scene folder's name).

        This fuser itself, unless its settings depend on the scene (the Tanks and Temples
        fuser with ``scene: auto`` answers a copy with that scene's official values).
        """
        return self

    @abstractmethod
    def fuse_reference(self, views: Sequence[FusionView], ref: int) -> ViewFusion:
        """Fuses reference view ``views[ref]`` against its ``sources``."""

    def references(self, views: Sequence[FusionView]) -> list[int]:
        """The reference views in processing order: every view with sources."""
        return [i for i in range(len(views)) if views[i].sources]

    @property
    def voxel_size(self) -> float | None:
        """Edge of the voxels :meth:`fuse` averages points in (``None``: no averaging)."""
        return None

    def iter_fuse(
        self, views: Sequence[FusionView], refs: Sequence[int] | None = None
    ) -> Iterator[ViewFusion]:
        """Yields one :class:`ViewFusion` per reference view, in order (default: every
        view with sources)."""
        for ref in self.references(views) if refs is None else refs:
            yield self.fuse_reference(views, ref)

    def fuse(self, views: Sequence[FusionView], refs: Sequence[int] | None = None) -> PointCloud:
        """Fuses every reference view into one cloud (on the CPU). Fusers with a
        :attr:`voxel_size` average it in voxels (see :mod:`mvskit.fusion.voxel`)."""
        return PointCloud.cat(r.points for r in self.iter_fuse(views, refs))
