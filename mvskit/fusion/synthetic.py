"""A synthetic multi-view scene with exact depth, for fusion tests and benchmarks.

Convention: world units are mm; cameras sit on a cap about 620 mm from the origin looking
at it (DTU-like: ``fx = 2892 * W / 1600``), with OpenCV axes. The scene is a textured
sphere (radius 70) at the origin in front of a plane 200 mm behind it; depth is the
ray-cast z-depth of the nearest surface (0 where a ray hits nothing).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import Tensor

from mvskit.io import write_cam, write_image, write_pair, write_pfm
from mvskit.kernel.interfaces.fuser import FusionView

SPHERE_RADIUS = 70.0
PLANE_Z = -200.0  # the plane z = PLANE_Z (world), facing the cameras


@dataclass
class SyntheticScene:
    """Views (with noisy depth) plus the exact depth maps they were made from."""

    views: list[FusionView]
    true_depth: Tensor  # (V, H, W)

    def surface_distance(self, xyz: Tensor) -> Tensor:
        """Distance of world points :math:`(N, 3)` to the nearest scene surface."""
        xyz = xyz.double()
        sphere = (xyz.norm(dim=1) - SPHERE_RADIUS).abs()
        plane = (xyz[:, 2] - PLANE_Z).abs()
        return torch.minimum(sphere, plane)


def _look_at(eye: Tensor) -> Tensor:
    """``cam_from_world`` of a camera at ``eye`` looking at the origin (y down)."""
    forward = -eye / eye.norm()
    up = torch.tensor([0.0, 0.0, 1.0], dtype=eye.dtype)
    right = torch.linalg.cross(forward, up)
    right = right / right.norm()
    down = torch.linalg.cross(forward, right)
    R = torch.stack((right, down, forward))
    T = torch.eye(4, dtype=eye.dtype)
    T[:3, :3] = R
    T[:3, 3] = -R @ eye
    return T


def _ray_cast(K: Tensor, cam_from_world: Tensor, H: int, W: int) -> tuple[Tensor, Tensor]:
    """z-depth :math:`(H, W)` and world points :math:`(H, W, 3)` of the first hit."""
    y, x = torch.meshgrid(
        torch.arange(H, dtype=torch.float64), torch.arange(W, dtype=torch.float64), indexing="ij"
    )
    rays_cam = torch.stack((x, y, torch.ones_like(x)), -1) @ torch.linalg.inv(K).T
    R, t = cam_from_world[:3, :3], cam_from_world[:3, 3]
    centre = -R.T @ t
    dirs = rays_cam @ R  # world directions per unit z-depth
    # sphere |c + s d|^2 = r^2
    a = (dirs * dirs).sum(-1)
    b = 2 * (dirs @ centre)
    c = centre @ centre - SPHERE_RADIUS**2
    disc = b * b - 4 * a * c
    s_sphere = (-b - disc.clamp_min(0).sqrt()) / (2 * a)
    s_sphere = torch.where((disc > 0) & (s_sphere > 0), s_sphere, math.inf)
    s_plane = (PLANE_Z - centre[2]) / dirs[..., 2]
    s_plane = torch.where(s_plane > 0, s_plane, math.inf)
    s = torch.minimum(s_sphere, s_plane)
    hit = torch.isfinite(s)
    depth = torch.where(hit, s, 0.0)
    pts = centre + depth.unsqueeze(-1) * dirs
    return depth, pts


def _texture(pts: Tensor) -> Tensor:
    """A smooth colour pattern of world points, uint8 :math:`(..., 3)`."""
    r = 0.5 + 0.5 * torch.sin(pts[..., 0] / 7.0) * torch.cos(pts[..., 1] / 9.0)
    g = 0.5 + 0.5 * torch.sin(pts[..., 2] / 5.0 + pts[..., 0] / 11.0)
    b = 0.5 + 0.5 * torch.cos((pts[..., 0] + pts[..., 1]) / 13.0)
    return (torch.stack((r, g, b), -1) * 255).round().clamp(0, 255).to(torch.uint8)


def write_mvsnet_scene(scene: SyntheticScene, folder: str | os.PathLike[str]) -> Path:
    """Writes the views in the MVSNet output layout (see :mod:`mvskit.fusion.scene`), with
    PNG images so colours survive exactly; returns the folder."""
    root = Path(folder)
    for v, view in enumerate(scene.views):
        stem = f"{v:08d}"
        write_pfm(root / "depth_est" / f"{stem}.pfm", view.depth.numpy())
        write_pfm(root / "confidence" / f"{stem}.pfm", view.confidence.numpy())
        write_cam(
            root / "cams" / f"{stem}_cam.txt",
            view.K.numpy(),
            view.cam_from_world.numpy(),
            425.0,
            2.5,
            192,
            902.5,
        )
        write_image(root / "images" / f"{stem}.png", view.image.numpy())
    write_pair(root / "pair.txt", [(v, list(view.sources)) for v, view in enumerate(scene.views)])
    return root


def synthetic_scene(
    num_views: int = 5,
    height: int = 48,
    width: int = 64,
    *,
    num_sources: int | None = None,
    noise: float = 0.1,
    outlier_fraction: float = 0.02,
    seed: int = 0,
) -> SyntheticScene:
    """Builds the scene.

    Args:
        num_views: V cameras (azimuth -25..25 degrees, elevation 10..30 degrees).
        height, width: depth-map size.
        num_sources: sources per view (the nearest by camera angle); default all others.
        noise: standard deviation of the Gaussian depth noise (mm).
        outlier_fraction: fraction of pixels whose depth is replaced by a random one.
        seed: generator seed.
    """
    if num_views < 2:
        raise ValueError(f"a scene needs at least 2 views, got {num_views}")
    g = torch.Generator().manual_seed(seed)
    fx = 2892.0 * width / 1600.0
    K = torch.tensor(
        [[fx, 0.0, width / 2 - 0.3], [0.0, fx * 0.997, height / 2 + 0.2], [0.0, 0.0, 1.0]],
        dtype=torch.float64,
    )
    cams, depths, images, eyes = [], [], [], []
    for v in range(num_views):
        u = v / max(1, num_views - 1)
        az = math.radians(-25 + 50 * u)
        el = math.radians(10 + 20 * ((v * 0.618) % 1.0))
        radius = 600.0 + 40.0 * ((v * 0.382) % 1.0)
        eye = radius * torch.tensor(
            [math.sin(az) * math.cos(el), -math.sin(el), math.cos(az) * math.cos(el)],
            dtype=torch.float64,
        )
        E = _look_at(eye)
        depth, pts = _ray_cast(K, E, height, width)
        cams.append(E)
        depths.append(depth)
        images.append(_texture(pts))
        eyes.append(eye / eye.norm())
    true = torch.stack(depths).float()
    noisy = true + noise * torch.randn(true.shape, generator=g)
    out = torch.rand(true.shape, generator=g) < outlier_fraction
    noisy = torch.where(out, 420 + 500 * torch.rand(true.shape, generator=g), noisy)
    noisy = torch.where(true > 0, noisy, 0.0).float()
    conf = (0.3 + 0.7 * torch.rand(true.shape, generator=g)).float()
    conf = torch.where(out, 0.3 * conf, conf)
    directions = torch.stack(eyes)
    similarity = directions @ directions.T
    n_src = num_views - 1 if num_sources is None else min(num_sources, num_views - 1)
    views = []
    for v in range(num_views):
        order = [int(i) for i in torch.argsort(similarity[v], descending=True) if int(i) != v]
        views.append(
            FusionView(
                depth=noisy[v],
                confidence=conf[v],
                image=images[v],
                K=K.float(),
                cam_from_world=cams[v].float(),
                sources=order[:n_src],
                name=f"{v:08d}",
            )
        )
    return SyntheticScene(views, true)
