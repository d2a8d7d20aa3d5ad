"""Voxel downsampling of point clouds, streamable over chunks.

Convention: the grid is anchored at the origin, voxel ``(i, j, k)`` holds the points with
``floor(xyz / size) == (i, j, k)``, so the result does not depend on the order or the
chunking of the input. Each occupied voxel gives one point: the mean position (float64
accumulation), the mean colour rounded to the nearest integer, and the smallest reference
view index among its points. Output points are sorted by voxel index (x major).
"""

from __future__ import annotations

import torch
from torch import Tensor

from mvskit.kernel.interfaces.fuser import PointCloud

_BITS = 21
_OFFSET = 1 << (_BITS - 1)


class VoxelGrid:
    """Accumulates points into voxels of edge ``size``; memory grows with the number of
    occupied voxels, not of points added.

    >>> grid = VoxelGrid(0.5)
    >>> for chunk in chunks:  # doctest: +SKIP
    ...     grid.add(chunk)
    >>> cloud = grid.cloud()  # doctest: +SKIP
    """

    def __init__(self, size: float) -> None:
        if not size > 0:
            raise ValueError(f"voxel size must be positive, got {size!r}")
        self.size = float(size)
        self._keys = torch.zeros(0, 3, dtype=torch.int64)
        self._xyz = torch.zeros(0, 3, dtype=torch.float64)
        self._rgb = torch.zeros(0, 3, dtype=torch.int64)
        self._count = torch.zeros(0, dtype=torch.int64)
        self._view = torch.zeros(0, dtype=torch.int64)
        self._pending: list[tuple[Tensor, ...]] = []
        self._pending_n = 0

    def add(self, cloud: PointCloud) -> None:
        """Adds a chunk of points."""
        if len(cloud) == 0:
            return
        xyz = cloud.xyz.detach().cpu().double()
        if not bool(torch.isfinite(xyz).all()):
            keep = torch.isfinite(xyz).all(1)
            cloud = PointCloud(cloud.xyz[keep], cloud.rgb[keep], cloud.view[keep])
            xyz = xyz[keep]
        keys = torch.floor(xyz / self.size).long()
        ones = torch.ones(len(keys), dtype=torch.int64)
        self._pending.append((keys, xyz, cloud.rgb.cpu().long(), ones, cloud.view.cpu().long()))
        self._pending_n += len(keys)
        if self._pending_n > max(len(self._keys), 1 << 20):
            self._reduce()

    def _reduce(self) -> None:
        if not self._pending:
            return
        parts = list(zip(*self._pending))
        keys = torch.cat([self._keys, *parts[0]])
        xyz = torch.cat([self._xyz, *parts[1]])
        rgb = torch.cat([self._rgb, *parts[2]])
        count = torch.cat([self._count, *parts[3]])
        view = torch.cat([self._view, *parts[4]])
        uniq, inverse = _unique_rows(keys)
        n = len(uniq)
        self._keys = uniq
        self._xyz = torch.zeros(n, 3, dtype=torch.float64).index_add_(0, inverse, xyz)
        self._rgb = torch.zeros(n, 3, dtype=torch.int64).index_add_(0, inverse, rgb)
        self._count = torch.zeros(n, dtype=torch.int64).index_add_(0, inverse, count)
        big = torch.iinfo(torch.int64).max
        self._view = torch.full((n,), big, dtype=torch.int64).scatter_reduce_(
            0, inverse, view, reduce="amin"
        )
        self._pending.clear()
        self._pending_n = 0

    def __len__(self) -> int:
        self._reduce()
        return len(self._keys)

    def cloud(self) -> PointCloud:
        """The downsampled cloud (float32 xyz, uint8 rgb) of everything added so far."""
        self._reduce()
        c = self._count.clamp_min(1)
        xyz = (self._xyz / c[:, None]).float()
        rgb = torch.div(2 * self._rgb + c[:, None], 2 * c[:, None], rounding_mode="floor")
        return PointCloud(xyz, rgb.clamp(0, 255).to(torch.uint8), self._view.clone())


def _unique_rows(keys: Tensor) -> tuple[Tensor, Tensor]:
    """Sorted unique rows of an :math:`(N, 3)` int64 tensor and the inverse index."""
    lo, hi = keys.min().item() if len(keys) else 0, keys.max().item() if len(keys) else 0
    if lo >= -_OFFSET and hi < _OFFSET:  # pack the three indices into one int64
        k = keys + _OFFSET
        packed = (k[:, 0] << (2 * _BITS)) | (k[:, 1] << _BITS) | k[:, 2]
        uniq, inverse = torch.unique(packed, sorted=True, return_inverse=True)
        mask = (1 << _BITS) - 1
        rows = torch.stack((uniq >> (2 * _BITS), (uniq >> _BITS) & mask, uniq & mask), 1)
        return rows - _OFFSET, inverse
    uniq, inverse = torch.unique(keys, dim=0, sorted=True, return_inverse=True)
    return uniq, inverse


def voxel_downsample(cloud: PointCloud, size: float) -> PointCloud:
    """One-shot :class:`VoxelGrid`: the voxel means of ``cloud``."""
    grid = VoxelGrid(size)
    grid.add(cloud)
    return grid.cloud()
