"""A straightforward per-source NumPy implementation of the consistency fusion.

This is the executable specification the vectorised :mod:`mvskit.fusion.consistency`
is tested against, and the baseline its benchmark compares with: one source view at a
time over full images, every level a separate mask, with the official scripts' numerics
(float32 camera algebra, float64 application, float32 casts, ``cv2.remap``).

Its sampling is the installed OpenCV's, so it matches the vectorised fusion run with
``remap`` set to :data:`REMAP_MODE`.

Convention: see :mod:`mvskit.fusion.consistency`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from mvskit.fusion.consistency import ConsistencyLevels
from mvskit.fusion.remap import RemapMode

#: the ``remap`` numerics of the installed OpenCV (4.x quantises positions to 1/32 px)
REMAP_MODE: RemapMode = "opencv5" if int(cv2.__version__.split(".")[0]) >= 5 else "opencv4"


@dataclass
class LoopResult:
    """``geo_mask``, ``final_mask`` and ``photo_mask`` :math:`(H, W)` bool, ``depth`` the
    fused depth (float64), ``xyz`` :math:`(N, 3)` float32 points of the final mask."""

    photo_mask: np.ndarray
    geo_mask: np.ndarray
    final_mask: np.ndarray
    depth: np.ndarray
    xyz: np.ndarray


def _reproject(depth_ref, K_ref, E_ref, depth_src, K_src, E_src, zero_z):
    H, W = depth_ref.shape
    gx, gy = np.meshgrid(np.arange(W), np.arange(H))
    x, y = gx.reshape(-1), gy.reshape(-1)
    pix = np.vstack((x, y, np.ones_like(x)))
    pts_ref = np.linalg.inv(K_ref) @ (pix * depth_ref.reshape(-1))
    pts_src = (E_src @ np.linalg.inv(E_ref)) @ np.vstack((pts_ref, np.ones_like(x)))
    q = K_src @ pts_src[:3]
    xy_src = q[:2] / q[2:3]
    map_x = xy_src[0].reshape(H, W).astype(np.float32)
    map_y = xy_src[1].reshape(H, W).astype(np.float32)
    sampled = cv2.remap(depth_src, map_x, map_y, interpolation=cv2.INTER_LINEAR)
    back = np.linalg.inv(K_src) @ (np.vstack((xy_src, np.ones_like(x))) * sampled.reshape(-1))
    pts_back = (E_ref @ np.linalg.inv(E_src)) @ np.vstack((back, np.ones_like(x)))
    d_reproj = pts_back[2].reshape(H, W).astype(np.float32)
    proj = K_ref @ pts_back[:3]
    if zero_z is not None:
        proj[2][proj[2] == 0] = zero_z
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = proj[:2] / proj[2:3]
    return d_reproj, xy[0].reshape(H, W).astype(np.float32), xy[1].reshape(H, W).astype(np.float32)


def loop_fuse_view(
    depth_ref: np.ndarray,
    K_ref: np.ndarray,
    E_ref: np.ndarray,
    confidence: np.ndarray,
    image: np.ndarray,
    sources: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]],
    levels: ConsistencyLevels,
    conf: float,
    *,
    zero_z: float | None = 1e-5,
    keep_confident: float | None = None,
) -> LoopResult:
    """Fuses one reference view, one source at a time.

    Args:
        depth_ref, confidence: :math:`(H, W)` float32.
        K_ref, E_ref: float32 intrinsics and ``cam_from_world``.
        image: :math:`(H, W, 3)` uint8 (only its size is checked here).
        sources: ``(depth, K, cam_from_world)`` of each source, float32.
        levels: consistency levels; conf: photometric threshold.
        zero_z: the value of an exactly zero reprojected z (None: leave it).
        keep_confident: keep the raw depth where confidence exceeds it (DTU: 0.75).
    """
    H, W = depth_ref.shape
    if image.shape[:2] != (H, W):
        raise ValueError(f"image {image.shape} does not match the depth map {depth_ref.shape}")
    x_ref, y_ref = np.meshgrid(np.arange(W), np.arange(H))
    votes = [np.zeros((H, W), np.int32) for _ in range(len(levels))]
    reprojected = []
    last_count = np.zeros((H, W), np.int32)
    for depth_src, K_src, E_src in sources:
        d_reproj, x_re, y_re = _reproject(depth_ref, K_ref, E_ref, depth_src, K_src, E_src, zero_z)
        with np.errstate(invalid="ignore", divide="ignore"):
            err_c = np.sqrt((x_re - x_ref) ** 2 + (y_re - y_ref) ** 2)
            err_d = np.abs(d_reproj - depth_ref) / depth_ref
        mask = None
        for j in range(len(levels)):
            mask = (err_c < levels.pixel[j]) & (err_d < np.float32(levels.relative[j]))
            votes[j] += mask
        assert mask is not None
        d_reproj[~mask] = 0
        reprojected.append(d_reproj)
        last_count += mask
    geo = np.zeros((H, W), bool)
    for j, need in enumerate(levels.min_views):
        geo |= votes[j] >= need
    total = np.zeros((H, W), np.float32)
    for d in reprojected:
        total = total + d
    depth = (total + depth_ref) / (last_count + 1)
    if keep_confident is not None:
        keep = confidence > np.float32(keep_confident)
        depth[keep] = depth_ref[keep]
    photo = confidence > np.float32(conf)
    final = photo & geo
    xs, ys, d = x_ref[final], y_ref[final], depth[final]
    cam = np.linalg.inv(K_ref) @ (np.vstack((xs, ys, np.ones_like(xs))) * d)
    world = np.linalg.inv(E_ref) @ np.vstack((cam, np.ones_like(xs)))
    return LoopResult(photo, geo, final, depth, world[:3].T.astype(np.float32))
