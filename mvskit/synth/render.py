"""Ray casting of synthetic scenes with open3d's ``RaycastingScene``.

Rays are built here rather than with ``create_rays_pinhole`` (whose rays pass through
``(u + 0.5, v + 0.5)``): the ray of pixel ``(u, v)`` is ``R^T K^-1 [u, v, 1]`` from the
camera centre, so integer coordinates are pixel centres. Its camera-frame z component is 1,
hence the hit distance along it is the z-depth; the depth is recomputed in float64 from the
hit point to remove the float32 rounding of the ray direction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from mvskit.synth.scene import Scene


@dataclass
class Hits:
    """Per-ray results (flat arrays of length N)."""

    depth: np.ndarray  # z-depth in the casting camera, 0 where nothing was hit
    points: np.ndarray  # (N, 3) world points (nan where nothing was hit)
    normals: np.ndarray  # (N, 3) unit normals facing the camera
    object_ids: np.ndarray  # (N,) index of the hit object, -1 where nothing was hit


def cast(scene: Scene, K: np.ndarray, cam_from_world: np.ndarray, pixels: np.ndarray) -> Hits:
    """Casts the rays of ``pixels`` :math:`(N, 2)` (``x, y``) of a camera."""
    R = cam_from_world[:3, :3].astype(np.float64)
    t = cam_from_world[:3, 3].astype(np.float64)
    center = -R.T @ t
    homo = np.concatenate([pixels.astype(np.float64), np.ones((len(pixels), 1))], axis=1)
    dirs = (np.linalg.inv(K.astype(np.float64)) @ homo.T).T @ R  # rows: R^T K^-1 p
    rays = np.concatenate([np.broadcast_to(center, dirs.shape), dirs], axis=1)
    tensor = o3d.core.Tensor(rays.astype(np.float32))  # type: ignore[call-overload]
    result = scene.raycaster.cast_rays(tensor)
    t_hit = result["t_hit"].numpy().astype(np.float64)
    hit = np.isfinite(t_hit)
    dirs32 = rays[:, 3:].astype(np.float32).astype(np.float64)
    points = center + t_hit[:, None] * dirs32
    points[~hit] = np.nan
    depth = np.where(hit, (points - center) @ R[2], 0.0)
    normals = result["primitive_normals"].numpy().astype(np.float64)
    flip = np.sum(normals * dirs, axis=1) > 0
    normals[flip] *= -1
    ids = result["geometry_ids"].numpy().astype(np.int64)
    ids[~hit] = -1
    return Hits(depth, points, normals, ids)


def pixel_grid(height: int, width: int, step: float = 1.0, offset: float = 0.0) -> np.ndarray:
    """Pixel coordinates :math:`(H W, 2)` ``x, y``, row-major, ``x = offset + step * j``."""
    ys, xs = np.meshgrid(np.arange(height), np.arange(width), indexing="ij")
    return np.stack([offset + step * xs.ravel(), offset + step * ys.ravel()], axis=1)


def render_depth(
    scene: Scene, K: np.ndarray, cam_from_world: np.ndarray, size: tuple[int, int]
) -> np.ndarray:
    """Exact z-depth :math:`(H, W)` float32 at pixel centres (0 where nothing is hit)."""
    H, W = size
    return cast(scene, K, cam_from_world, pixel_grid(H, W)).depth.reshape(H, W).astype(np.float32)


def _albedo(scene: Scene, hits: Hits) -> np.ndarray:
    albedo = np.zeros((len(hits.depth), 3), dtype=np.float32)
    for k, obj in enumerate(scene.objects):
        sel = hits.object_ids == k
        if np.any(sel):
            values = obj.texture.albedo(hits.points[sel])
            if scene.appearance is not None:
                values = scene.appearance.albedo(values, hits.points[sel], obj.texture.base)
            albedo[sel] = values
    return albedo


def render_images(
    scene: Scene,
    K: np.ndarray,
    cam_from_world: np.ndarray,
    size: tuple[int, int],
    supersample: int = 2,
    gain: np.ndarray | None = None,
) -> list[np.ndarray]:
    """One ``uint8`` :math:`(H, W, 3)` image per lighting of the scene; each pixel is the
    mean of ``supersample`` x ``supersample`` rays spread evenly over its area.

    The scene's :class:`~mvskit.synth.texture.Appearance`, when it has one, changes the
    albedo and adds its view-dependent highlight; ``gain`` :math:`(3,)` multiplies the
    colour channels before quantisation (a camera's exposure and white balance)."""
    H, W = size
    offsets = (np.arange(supersample) + 0.5) / supersample - 0.5
    grid = pixel_grid(H, W)
    center = -cam_from_world[:3, :3].T @ cam_from_world[:3, 3]
    samples = []
    for dy in offsets:
        for dx in offsets:
            hits = cast(scene, K, cam_from_world, grid + np.array([dx, dy]))
            highlight = None
            if scene.appearance is not None and scene.appearance.specular_light is not None:
                highlight = scene.appearance.specular(hits.points, hits.normals, center)
                highlight = highlight.astype(np.float32)[:, None]
            samples.append((hits, _albedo(scene, hits), highlight))
    images = []
    for lighting in scene.lightings:
        colour = np.zeros((H * W, 3), dtype=np.float32)
        for hits, albedo, highlight in samples:
            colour += albedo * lighting.shade(hits.normals).astype(np.float32)[:, None]
            if highlight is not None:
                colour += highlight
        colour /= len(samples)
        if gain is not None:
            colour *= np.asarray(gain, dtype=np.float32)
        rgb = np.clip(np.round(colour * 255.0), 0, 255).astype(np.uint8)
        images.append(rgb.reshape(H, W, 3))
    return images
