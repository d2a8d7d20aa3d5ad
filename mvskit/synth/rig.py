"""DTU-like camera rigs for synthetic scenes.

A reference camera looks at a target point 560-720 mm ahead; the sources sit on an arc
through the reference centre around that target (horizontal, vertical or tilted), at
about +-5 degrees, +-9 degrees, +-13 degrees, ... alternating sides, each looking at the
target with a small roll. Intrinsics are DTU-like (focal length about 1.8 image widths,
principal point near the centre) with per-view jitter. The whole rig is rotated and
translated in the world frame, so no extrinsic is the identity. Units are mm; ``K`` is in
pixels with integer coordinates at pixel centres; ``cam_from_world`` is world-to-camera
with OpenCV axes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mvskit.colmap.model import qvec_to_rotmat


@dataclass(frozen=True)
class Rig:
    """Cameras of a synthetic dataset.

    Attributes:
        K: :math:`(V, 3, 3)` float64 intrinsics of the ``size`` images.
        cam_from_world: :math:`(V, 4, 4)` float64.
        size: ``(H, W)``.
        target: :math:`(3,)` the look-at point (world, mm).
        world_from_rig: :math:`(4, 4)` the rig frame (reference camera at the origin,
            looking along +z) in the world.
    """

    K: np.ndarray
    cam_from_world: np.ndarray
    size: tuple[int, int]
    target: np.ndarray
    world_from_rig: np.ndarray

    @property
    def num_views(self) -> int:
        return int(self.K.shape[0])

    @property
    def centers(self) -> np.ndarray:
        """:math:`(V, 3)` camera centres in the world."""
        R = self.cam_from_world[:, :3, :3]
        t = self.cam_from_world[:, :3, 3]
        return -np.einsum("vji,vj->vi", R, t)


def rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by ``angle`` (radians) about ``axis`` (Rodrigues)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    Kx = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * Kx + (1 - np.cos(angle)) * (Kx @ Kx)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly distributed rotation (normalised Gaussian quaternion)."""
    return qvec_to_rotmat(rng.normal(size=4))


def look_at(center: np.ndarray, target: np.ndarray, down: np.ndarray, roll: float = 0.0):
    """World-to-camera 4x4 of a camera at ``center`` whose optical axis (+z) points at
    ``target`` and whose +y is as close to ``down`` as possible, rolled by ``roll``."""
    z = target - center
    z = z / np.linalg.norm(z)
    x = np.cross(down, z)
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])  # rows: camera axes in the world
    if roll:
        R = rotation(np.array([0.0, 0.0, 1.0]), roll) @ R
    E = np.eye(4)
    E[:3, :3] = R
    E[:3, 3] = -R @ center
    return E


def arc_angles(num_sources: int, rng: np.random.Generator) -> list[float]:
    """Source angles in degrees: +-(3.5..6.5), +-(7..10.5), +-(11..14.5), ..."""
    angles = []
    for k in range(num_sources):
        ring = k // 2
        low, high = (3.5, 6.5) if ring == 0 else (3.0 + 4.0 * ring, 6.5 + 4.0 * ring)
        sign = 1.0 if k % 2 == 0 else -1.0
        angles.append(sign * rng.uniform(low, high))
    return angles


def dtu_like_rig(rng: np.random.Generator, num_views: int, size: tuple[int, int]) -> Rig:
    """A reference and ``num_views - 1`` sources (see the module docstring)."""
    H, W = size
    focal = 1.8 * max(W, 4.0 * H / 3.0)
    distance = rng.uniform(560.0, 720.0)
    target_rig = np.array([0.0, 0.0, distance])
    mode = rng.choice(["horizontal", "vertical", "tilted"], p=[0.5, 0.25, 0.25])
    tilt = {"horizontal": 0.0, "vertical": np.pi / 2}.get(str(mode), rng.uniform(0, np.pi))
    # arc axis: perpendicular to the optical axis, tilted in the image plane
    axis = np.array([np.sin(tilt), np.cos(tilt), 0.0])
    angles = [0.0, *arc_angles(num_views - 1, rng)]

    R_w = random_rotation(rng)
    t_w = rng.normal(scale=300.0, size=3)
    world_from_rig = np.eye(4)
    world_from_rig[:3, :3], world_from_rig[:3, 3] = R_w, t_w

    Ks, Es = [], []
    for v, angle in enumerate(angles):
        R_arc = rotation(axis, np.deg2rad(angle))
        center = target_rig + R_arc @ (np.zeros(3) - target_rig)
        if v:
            center = center + rng.normal(scale=1.5, size=3)
        down = R_arc @ np.array([0.0, 1.0, 0.0])
        roll = np.deg2rad(rng.uniform(-0.7, 0.7)) if v else 0.0
        E_rig = look_at(center, target_rig, down, roll)
        Es.append(E_rig @ np.linalg.inv(world_from_rig))
        fx = focal * (1 + rng.uniform(-0.003, 0.003))
        fy = focal * (1 + rng.uniform(-0.003, 0.003))
        cx = (W - 1) / 2 + rng.uniform(-0.01, 0.01) * W
        cy = (H - 1) / 2 + rng.uniform(-0.01, 0.01) * H
        Ks.append(np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]))
    target = R_w @ target_rig + t_w
    return Rig(np.stack(Ks), np.stack(Es), (H, W), target, world_from_rig)
