"""Random synthetic scenes: a slanted textured wall, an optional floor and second wall, and
boxes, spheres and thin poles in front of it (occlusions, slanted and curved surfaces).

Objects are placed in the rig frame (reference camera at the origin looking along +z, mm)
between about 450 and 950 mm, inside the reference's field of view, then moved into the
world frame. Each object has its own world-space texture (:mod:`mvskit.synth.texture`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import open3d as o3d

from mvskit.synth.rig import Rig, random_rotation, rotation
from mvskit.synth.texture import Appearance, Lighting, Texture, random_lighting, random_texture


@dataclass
class SceneObject:
    kind: str
    mesh: o3d.geometry.TriangleMesh
    texture: Texture


@dataclass
class Scene:
    """Objects in world coordinates, plus one lighting per light index and the changes
    to the images only (``appearance``, for the phenomena of :mod:`mvskit.synth.phenomena`)."""

    objects: list[SceneObject]
    lightings: list[Lighting]
    appearance: Appearance | None = None
    _raycaster: o3d.t.geometry.RaycastingScene | None = field(default=None, repr=False)

    @property
    def raycaster(self) -> o3d.t.geometry.RaycastingScene:
        """An open3d ``RaycastingScene`` holding every object; geometry id = object index."""
        if self._raycaster is None:
            scene = o3d.t.geometry.RaycastingScene()
            for obj in self.objects:
                scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(obj.mesh))
            self._raycaster = scene
        return self._raycaster


def _quad(center: np.ndarray, normal: np.ndarray, size: float, spin: float):
    n = normal / np.linalg.norm(normal)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(n, helper)
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    R = rotation(n, spin)
    u, v = R @ u, R @ v
    h = size / 2
    corners = [center + a * h * u + b * h * v for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    mesh = o3d.geometry.TriangleMesh()
    mesh.vertices = o3d.utility.Vector3dVector(np.array(corners))
    mesh.triangles = o3d.utility.Vector3iVector(np.array([[0, 1, 2], [0, 2, 3]]))
    return mesh


def _tilted(rng: np.random.Generator, base: np.ndarray, max_degrees: float) -> np.ndarray:
    axis = rng.normal(size=3)
    axis -= axis @ base * base
    return rotation(axis, np.deg2rad(rng.uniform(0, max_degrees))) @ base


def _place(mesh: o3d.geometry.TriangleMesh, R: np.ndarray, at: np.ndarray):
    mesh.rotate(R, center=np.zeros(3))
    mesh.translate(at)
    return mesh


#: Every surface stays at least this far (mm) from every camera centre.
CAMERA_CLEARANCE = 150.0


def _clear_plane(point: np.ndarray, normal: np.ndarray, centers: np.ndarray) -> np.ndarray:
    """``point`` moved along ``normal`` so that every camera centre (rig frame) is on the
    reference camera's side of the plane, at least :data:`CAMERA_CLEARANCE` from it."""
    n = normal / np.linalg.norm(normal)
    side = np.sign(n @ (centers[0] - point)) or 1.0
    gap = (side * (centers - point) @ n).min()
    if gap < CAMERA_CLEARANCE:
        point = point - side * (CAMERA_CLEARANCE - gap) * n
    return point


def _clear_of_cameras(
    at: np.ndarray, radius: float, centers: np.ndarray, axis: np.ndarray | None = None
) -> bool:
    """Whether a body of ``radius`` around ``at`` (or around the line through ``at`` along
    ``axis``) keeps :data:`CAMERA_CLEARANCE` from every camera centre."""
    d = centers - at
    if axis is not None:
        a = axis / np.linalg.norm(axis)
        d = d - np.outer(d @ a, a)
    return bool((np.linalg.norm(d, axis=1) >= radius + CAMERA_CLEARANCE).all())


def _frustum_point(
    rng: np.random.Generator, z: float, half_w: float, half_h: float, fill: float = 0.75
) -> np.ndarray:
    return np.array(
        [rng.uniform(-fill, fill) * half_w * z, rng.uniform(-fill, fill) * half_h * z, z]
    )


def random_scene(
    rng: np.random.Generator, rig: Rig, min_wavelength: float, num_lights: int = 1
) -> Scene:
    """A random scene in front of ``rig`` (see the module docstring)."""
    H, W = rig.size
    K = rig.K[0]
    half_w, half_h = (W / 2) / K[0, 0], (H / 2) / K[1, 1]  # tangent of the half field of view
    target_z = float(np.linalg.norm(rig.target - rig.centers[0]))
    rig_from_world = np.linalg.inv(rig.world_from_rig)
    centers = rig.centers @ rig_from_world[:3, :3].T + rig_from_world[:3, 3]
    objects: list[tuple[str, o3d.geometry.TriangleMesh]] = []

    wall_z = rng.uniform(max(target_z + 90, 760.0), 880.0)
    wall_normal = _tilted(rng, np.array([0.0, 0.0, -1.0]), 32.0)
    at = _clear_plane(np.array([0.0, 0.0, wall_z]), wall_normal, centers)
    objects.append(("wall", _quad(at, wall_normal, 3000.0, rng.uniform(0, np.pi))))
    if rng.random() < 0.6:
        floor_y = rng.uniform(0.45, 0.8) * half_h * target_z
        normal = _tilted(rng, np.array([0.0, -1.0, 0.0]), 12.0)
        at = _clear_plane(np.array([0.0, floor_y, wall_z - 300]), normal, centers)
        objects.append(("floor", _quad(at, normal, 2500.0, rng.uniform(0, np.pi))))
    if rng.random() < 0.3:
        side = rng.choice([-1.0, 1.0])
        x = side * rng.uniform(0.5, 0.85) * half_w * target_z
        normal = _tilted(rng, np.array([-side, 0.0, -0.3]), 15.0)
        at = _clear_plane(np.array([x, 0.0, wall_z - 150]), normal, centers)
        objects.append(("wall", _quad(at, normal, 2000.0, rng.uniform(0, np.pi))))
    near, far = 470.0, wall_z - 70.0
    for _ in range(rng.integers(1, 6)):
        extent = rng.uniform(40.0, 150.0, size=3)
        z = rng.uniform(near + extent.max(), far)
        box = o3d.geometry.TriangleMesh.create_box(*extent)
        box.translate(-extent / 2)
        at = _frustum_point(rng, z, half_w, half_h)
        R_box = random_rotation(rng)
        if _clear_of_cameras(at, float(np.linalg.norm(extent)) / 2, centers):
            objects.append(("box", _place(box, R_box, at)))
    for _ in range(rng.integers(0, 4)):
        radius = rng.uniform(25.0, 70.0)
        z = rng.uniform(near + radius, far)
        sphere = o3d.geometry.TriangleMesh.create_sphere(radius, resolution=40)
        at = _frustum_point(rng, z, half_w, half_h)
        if _clear_of_cameras(at, radius, centers):
            objects.append(("sphere", _place(sphere, np.eye(3), at)))
    for _ in range(rng.integers(0, 3)):
        radius = rng.uniform(6.0, 15.0)
        z = rng.uniform(near + 40, far)
        pole = o3d.geometry.TriangleMesh.create_cylinder(radius, 1500.0, resolution=24)
        R = rotation(np.array([1.0, 0.0, 0.0]), np.pi / 2)  # along y (image vertical)
        R = rotation(np.array([0.0, 0.0, 1.0]), np.deg2rad(rng.uniform(-25, 25))) @ R
        at = _frustum_point(rng, z, half_w, half_h)
        at[1] = 0.0
        if _clear_of_cameras(at, radius, centers, axis=R @ np.array([0.0, 0.0, 1.0])):
            objects.append(("pole", _place(pole, R, at)))

    world = rig.world_from_rig
    scene_objects = []
    for kind, mesh in objects:
        mesh.transform(world)
        scene_objects.append(SceneObject(kind, mesh, random_texture(rng, min_wavelength)))
    towards = world[:3, :3] @ np.array([0.0, -0.3, -1.0])
    towards /= np.linalg.norm(towards)
    lightings = [random_lighting(rng, towards) for _ in range(num_lights)]
    return Scene(scene_objects, lightings)
