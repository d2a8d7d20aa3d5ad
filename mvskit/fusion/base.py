"""The shared machinery of the geometric-consistency fusers (pcd and dynamic).

Convention: see :mod:`mvskit.fusion.consistency`. A reference pixel becomes a point when
its confidence passes the photometric threshold and its depth passes the geometric check;
the point is the back-projection of its fused depth at the pixel itself (no 3D
averaging), coloured by the reference image, in row-major pixel order, reference views in
scene order.
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Sequence
from typing import ClassVar, Literal

import torch
from pydantic import Field
from torch import Tensor

from mvskit.fusion.consistency import (
    ConsistencyLevels,
    Kernel,
    PairCameras,
    check_consistency,
    uses_fused_kernel,
)
from mvskit.fusion.fused import fused_points
from mvskit.fusion.remap import PaddedImages
from mvskit.fusion.voxel import VoxelGrid
from mvskit.kernel.interfaces.fuser import Fuser, FusionView, PointCloud, ViewFusion
from mvskit.kernel.settings import ComponentConfig


class FuserSettings(ComponentConfig):
    """Settings every consistency fuser has."""

    type: str
    precision: Literal["float64", "float32"] = Field(
        "float64",
        description="float64: the official numerics (masks reproduce the official to the "
        "bit); float32: faster on accelerators without fast float64",
    )
    remap: Literal["opencv5", "opencv4"] = Field(
        "opencv5", description="bilinear sampling numerics of OpenCV 5 (exact) or 4 (1/32 px)"
    )
    chunk_pixels: int | None = Field(
        None,
        ge=1024,
        description="(pixel, source) pairs processed at once, the working-memory bound "
        "(default 131072 on a CPU, 4194304 on a GPU)",
    )
    voxel_size: float | None = Field(
        None, gt=0, description="if set, average the fused cloud in voxels of this size"
    )
    threads: int | None = Field(
        None,
        ge=1,
        description="CPU threads working on chunks side by side (default: torch's count)",
    )
    kernel: Kernel = Field(
        "auto",
        description="fused: the consistency check as one compiled loop (numba; CPU, "
        "float64); tensor: as tensor operations (any device); auto: fused where it applies. "
        "Both give the same results",
    )
    full_masks: bool = Field(
        False,
        description="run the geometric test at every pixel (for the saved masks); by "
        "default only where the photometric test passes, which gives the same points",
    )


class ConsistencyFuser(Fuser):
    """Base of the fusers built on :func:`~mvskit.fusion.consistency.check_consistency`.

    Subclasses define :meth:`levels`, :meth:`confidence` and the photometric threshold;
    they may set ``zero_z`` and override :meth:`keep_reference_depth`.
    """

    config: FuserSettings
    #: value for a reprojected homogeneous z of exactly 0 (None: leave the division by 0)
    zero_z: ClassVar[float | None] = 1e-5
    _frame_buffer: Tensor | None = None

    def _buffer(self, sources: Sequence[FusionView], device: torch.device) -> Tensor:
        """The framed source maps' buffer, kept from one reference view to the next (a new
        one each time would be faulted in again, page by page). A fuser instance therefore
        fuses one reference view at a time, as ``iter_fuse`` does."""
        need = PaddedImages.buffer_size(len(sources), *sources[0].depth.shape)
        buffer = self._frame_buffer
        if buffer is None or buffer.device != device or buffer.numel() < need:
            buffer = torch.empty(need, dtype=torch.float32, device=device)
            self._frame_buffer = buffer
        return buffer

    @property
    def voxel_size(self) -> float | None:
        return self.config.voxel_size

    def fuse(self, views: Sequence[FusionView], refs: Sequence[int] | None = None) -> PointCloud:
        if not self.voxel_size:
            return super().fuse(views, refs)
        grid = VoxelGrid(self.voxel_size)
        for result in self.iter_fuse(views, refs):
            grid.add(result.points)
        return grid.cloud()

    @abstractmethod
    def levels(self, num_sources: int) -> ConsistencyLevels:
        """The consistency levels for a reference view with ``num_sources`` sources."""

    @abstractmethod
    def confidence(self, view: FusionView, where: str) -> Tensor:
        """The :math:`(H, W)` float32 confidence the photometric test thresholds."""

    @abstractmethod
    def confidence_threshold(self) -> float:
        """Photometric pass: confidence strictly above this (compared in float32)."""

    def keep_reference_depth(self, view: FusionView, confidence: Tensor) -> Tensor | None:
        """:math:`(H, W)` bool where the raw reference depth replaces the fused one."""
        return None

    @property
    def dtype(self) -> torch.dtype:
        return torch.float64 if self.config.precision == "float64" else torch.float32

    def fuse_reference(self, views: Sequence[FusionView], ref: int) -> ViewFusion:
        view = views[ref]
        where = f"view {ref}" + (f" ({view.name})" if view.name else "")
        view.check(where)
        if not view.sources:
            raise ValueError(f"{where}: has no source views to check against")
        bad = [s for s in view.sources if not 0 <= s < len(views) or s == ref]
        if bad:
            raise ValueError(
                f"{where}: invalid source indices {bad} (the scene has {len(views)} views)"
            )
        # a scene may load source views without their colours (MVSNetScene.source_view)
        as_source = getattr(views, "source_view", None)
        sources = [as_source(s) if callable(as_source) else views[s] for s in view.sources]
        for s, src in zip(view.sources, sources):
            src.check(f"view {s}")
        sizes = {tuple(src.depth.shape) for src in sources}
        if len(sizes) != 1:
            raise ValueError(f"{where}: its source depth maps differ in size: {sorted(sizes)}")
        dev = self.device
        cams = PairCameras.build(
            view.K,
            view.cam_from_world,
            torch.stack([src.K for src in sources]),
            torch.stack([src.cam_from_world for src in sources]),
            dtype=self.dtype,
            device=dev,
        )
        depth = view.depth.to(device=dev, dtype=torch.float32)
        conf = self.confidence(view, where).to(device=dev, dtype=torch.float32)
        threshold = torch.tensor(self.confidence_threshold(), dtype=torch.float32, device=dev)
        photo = conf > threshold
        buffer = self._buffer(sources, dev)
        padded = PaddedImages([src.depth.to(dev) for src in sources], out=buffer)
        fused_kernel = uses_fused_kernel(self.config.kernel, dev, self.dtype)
        checked = torch.nonzero(photo.reshape(-1)).squeeze(1) if fused_kernel else photo
        levels = self.levels(len(sources))
        result = check_consistency(
            depth,
            padded,
            cams,
            levels,
            remap=self.config.remap,
            zero_z=self.zero_z,
            chunk_pixels=self.config.chunk_pixels or (1 << 22 if dev.type == "cuda" else 1 << 17),
            pixels=None if self.config.full_masks else checked,
            workers=self.config.threads or torch.get_num_threads(),
            kernel=self.config.kernel,
        )
        final = photo & result.geo_mask
        keep = self.keep_reference_depth(view, conf)
        if fused_kernel:
            # the photometric pixels that passed, fused and back-projected in one loop
            xyz, rgb = fused_points(
                checked, final.shape[1], result.pass_level, len(levels), result.depth_sum,
                result.num_consistent, depth, keep, cams.ref_inv_K, cams.world_from_ref,
                view.image,
            )  # fmt: skip
            view_index = torch.full((len(xyz),), ref, dtype=torch.int64)
            points = PointCloud(xyz, rgb, view_index)
        else:
            # only the points need a fused depth: taken at the final pixels (row-major
            # flat indices, cheaper to gather than 2-D ones)
            index = torch.nonzero(final.reshape(-1)).squeeze(1)
            fused = result.fused_depth(depth, index)
            if keep is not None:
                at = lambda t: t.reshape(-1).index_select(0, index)  # noqa: E731
                fused = torch.where(at(keep.to(dev)), at(depth).double(), fused)
            points = _points(fused, index, final.shape[1], cams, view.image.to(dev), ref)
        return ViewFusion(ref, points, photo, result.geo_mask, final, result.pass_level)


def _points(
    depth: Tensor, index: Tensor, W: int, cams: PairCameras, image: Tensor, ref: int
) -> PointCloud:
    """Back-projects the fused ``depth`` (float64) of the pixels at the flat row-major
    ``index`` of an image ``W`` pixels wide."""
    dtype = cams.ref_inv_K.dtype
    d = depth.to(dtype)
    x = (index % W).to(dtype)
    y = torch.div(index, W, rounding_mode="floor").to(dtype)
    cam = cams.ref_inv_K @ torch.stack((x * d, y * d, d))
    world = cams.world_from_ref[:, :3] @ cam + cams.world_from_ref[:, 3:]
    rgb = image.reshape(-1, 3).index_select(0, index)
    view = torch.full((len(d),), ref, dtype=torch.int64, device=d.device)
    return PointCloud(world.T.float().contiguous(), rgb, view)
