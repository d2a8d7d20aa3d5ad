"""Pinhole cameras: scaling, cropping, projection and back-projection.

Convention (one for the whole project): integer pixel coordinates ``(x, y)`` are pixel
centres, ``x`` is the column and ``y`` the row. ``K`` maps camera coordinates to pixels,
``cam_from_world`` is world-to-camera with OpenCV axes (x right, y down, z forward), and
depth is z-depth. With this convention a map of stride ``s`` produced by "same"-padded
stride-2 convolutions samples image pixel ``s * i`` at its index ``i``, so its intrinsics
are ``K`` with rows 0 and 1 divided by ``s`` (``scale_intrinsics(K, 1/s)``), which is also
what the official cascade implementations use.
"""

from __future__ import annotations

import torch
from torch import Tensor

from mvskit.utils.shapes import check_shape

__all__ = [
    "back_project",
    "crop_intrinsics",
    "invert_rigid",
    "pixel_grid",
    "project",
    "projection_matrix",
    "relative_pose",
    "relative_projection",
    "scale_intrinsics",
]


def scale_intrinsics(
    K: Tensor, sx: float, sy: float | None = None, *, pixel_centres: bool = False
) -> Tensor:
    """Intrinsics of an image resampled by ``(sx, sy)``.

    Args:
        K: :math:`(..., 3, 3)`.
        sx, sy: scale factors (new size / old size); ``sy`` defaults to ``sx``.
        pixel_centres: ``False`` scales rows 0 and 1 directly (pixel ``i`` of the new map
            looks at old pixel ``i / s``: strided sampling, what cascade networks assume);
            ``True`` keeps pixel areas aligned (``x' = s (x + 0.5) - 0.5``), which is what an
            image resize with pixel-centre sampling (OpenCV, ``align_corners=False``) does.
    """
    sy = sx if sy is None else sy
    out = K.clone()
    out[..., 0, :] = out[..., 0, :] * sx
    out[..., 1, :] = out[..., 1, :] * sy
    if pixel_centres:
        out[..., 0, 2] = out[..., 0, 2] + 0.5 * sx - 0.5
        out[..., 1, 2] = out[..., 1, 2] + 0.5 * sy - 0.5
    return out


def crop_intrinsics(K: Tensor, left: float, top: float) -> Tensor:
    """Intrinsics after cropping ``left`` columns and ``top`` rows off the image."""
    out = K.clone()
    out[..., 0, 2] = out[..., 0, 2] - left
    out[..., 1, 2] = out[..., 1, 2] - top
    return out


def projection_matrix(K: Tensor, cam_from_world: Tensor) -> Tensor:
    """The 4x4 pixel projection ``[K E_3x4; 0 0 0 1]``.

    Args:
        K: :math:`(..., 3, 3)`.
        cam_from_world: :math:`(..., 4, 4)`.

    Returns:
        :math:`(..., 4, 4)`; maps homogeneous world points to ``(x z, y z, z, 1)``.
    """
    check_shape(K, "K", (*K.shape[:-2], 3, 3))
    check_shape(cam_from_world, "cam_from_world", (*K.shape[:-2], 4, 4))
    proj = cam_from_world.clone()
    proj[..., :3, :4] = torch.matmul(K, cam_from_world[..., :3, :4])
    return proj


def relative_projection(proj_ref: Tensor, proj_src: Tensor) -> Tensor:
    """``proj_src @ inverse(proj_ref)``: reference ``(x z, y z, z, 1)`` to source.

    Args:
        proj_ref: :math:`(B, 1, 4, 4)` (or broadcastable to ``proj_src``).
        proj_src: :math:`(B, S, 4, 4)`.
    """
    return torch.matmul(proj_src, torch.inverse(proj_ref))


def relative_pose(ref_from_world: Tensor, src_from_world: Tensor) -> Tensor:
    """``src_from_ref = src_from_world @ inverse(ref_from_world)`` (rigid, inverted exactly)."""
    return torch.matmul(src_from_world, invert_rigid(ref_from_world))


def invert_rigid(T: Tensor) -> Tensor:
    """Inverse of rigid 4x4 transforms :math:`(..., 4, 4)` via ``[R^T, -R^T t]``."""
    R = T[..., :3, :3]
    t = T[..., :3, 3:]
    out = torch.zeros_like(T)
    Rt = R.transpose(-1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3:] = -torch.matmul(Rt, t)
    out[..., 3, 3] = 1
    return out


def pixel_grid(
    height: int,
    width: int,
    *,
    dtype: torch.dtype = torch.float32,
    device: torch.device | None = None,
) -> Tensor:
    """Homogeneous integer pixel coordinates :math:`(3, H W)`, row-major (x fastest)."""
    y, x = torch.meshgrid(
        torch.arange(height, dtype=dtype, device=device),
        torch.arange(width, dtype=dtype, device=device),
        indexing="ij",
    )
    x = x.reshape(-1)
    y = y.reshape(-1)
    return torch.stack((x, y, torch.ones_like(x)))


def back_project(depth: Tensor, K: Tensor, cam_from_world: Tensor | None = None) -> Tensor:
    """Points of a depth map.

    Args:
        depth: :math:`(B, H, W)` z-depth.
        K: :math:`(B, 3, 3)`.
        cam_from_world: optional :math:`(B, 4, 4)`; when given the points are in world
            coordinates, otherwise in camera coordinates.

    Returns:
        :math:`(B, H, W, 3)`.
    """
    chk = check_shape(depth, "depth", ("B", "H", "W"))
    chk.check(K, "K", ("B", 3, 3))
    B, H, W = depth.shape
    pix = pixel_grid(H, W, dtype=depth.dtype, device=depth.device)
    rays = torch.matmul(torch.inverse(K), pix)  # (B, 3, HW)
    pts = rays * depth.reshape(B, 1, H * W)
    if cam_from_world is not None:
        chk.check(cam_from_world, "cam_from_world", ("B", 4, 4))
        world_from_cam = invert_rigid(cam_from_world)
        pts = torch.matmul(world_from_cam[:, :3, :3], pts) + world_from_cam[:, :3, 3:]
    return pts.transpose(1, 2).reshape(B, H, W, 3)


def project(
    points: Tensor, K: Tensor, cam_from_world: Tensor | None = None, eps: float = 1e-9
) -> tuple[Tensor, Tensor]:
    """Projects points to pixels.

    Args:
        points: :math:`(B, N, 3)` world points (camera points if ``cam_from_world`` is None).
        K: :math:`(B, 3, 3)`.
        cam_from_world: optional :math:`(B, 4, 4)`.

    Returns:
        ``(pixels (B, N, 2), depth (B, N))``.
    """
    chk = check_shape(points, "points", ("B", "N", 3))
    chk.check(K, "K", ("B", 3, 3))
    pts = points.transpose(1, 2)
    if cam_from_world is not None:
        chk.check(cam_from_world, "cam_from_world", ("B", 4, 4))
        pts = torch.matmul(cam_from_world[:, :3, :3], pts) + cam_from_world[:, :3, 3:]
    uvz = torch.matmul(K, pts)
    z = uvz[:, 2]
    safe = torch.where(z.abs() < eps, torch.full_like(z, eps), z)
    return (uvz[:, :2] / safe.unsqueeze(1)).transpose(1, 2), z
