"""Known failure cases of MVS put into synthetic scenes under control, each with a mask.

=============  ===========================================================  ==============
phenomenon     how it is made                                               changes
=============  ===========================================================  ==============
textureless    world-space balls on surfaces the reference sees; inside,    images
               the albedo is the object's constant base colour
repetitive     world-space balls whose albedo is a high-contrast            images
               checkerboard of one period (two axes parallel to the
               reference image plane)
occlusion      extra box occluders near the cameras; the mask: pixels       geometry
               within ``occlusion_band`` pixels of a depth discontinuity
               between objects, or occluded in one of the view's nearest
               ``occlusion_sources`` views
thin           rods a ``thin_width``-pixel diameter wide at their depth     geometry
               (real, ray-cast cylinders)
specular       a white light adding a sharp Blinn-Phong highlight to        images
               every surface, aimed so the reference sees it
exposure       a per-view gain and white balance (one factor per colour     images
               channel) applied before quantisation
=============  ===========================================================  ==============

Geometry phenomena are real geometry, so the ray-cast depth stays exact; appearance
phenomena change the images only. Each phenomenon draws from its own random stream
(``seed``, scan, phenomenon), so the base scene is the same with or without phenomena; the
appearance patches and the highlight are placed after the geometry phenomena (on
surfaces the reference sees, not on rods, texture-less and repetitive patches apart from
each other). Masks are at the resolution of the depth they sit beside
and are false where nothing was hit. See ``docs/synthetic.md``.
"""

from __future__ import annotations

import colorsys
import dataclasses
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import open3d as o3d

from mvskit.evaluation.phenomena import PHENOMENA
from mvskit.synth.render import Hits, cast
from mvskit.synth.rig import Rig, random_rotation, rotation
from mvskit.synth.scene import Scene, SceneObject, _clear_of_cameras, _frustum_point
from mvskit.synth.texture import Appearance, Patches, random_texture

#: Kinds of the objects the phenomena add to a scene.
ROD, OCCLUDER = "rod", "occluder"
#: Relative depth step between two neighbouring pixels of different objects that counts
#: as a discontinuity.
DISCONTINUITY = 0.02
#: A point is occluded in another view where that view's depth is this much (relative)
#: nearer than the point.
OCCLUDED = 0.02


@dataclass(frozen=True)
class PhenomenaSettings:
    """The strength of each phenomenon (lengths in pixels are in the reference image;
    fractions of the image width scale with the image size).

    Attributes:
        textureless_patches: number of texture-less patches per scene.
        textureless_radius: their radius, as a fraction of the image width.
        repetitive_patches: number of repetitive patches per scene.
        repetitive_radius: their radius, as a fraction of the image width.
        repetitive_period: the pattern's period, as a fraction of the image width.
        repetitive_contrast: the pattern's relative amplitude (0-1).
        occluders: extra boxes placed 470-560 mm from the reference camera.
        occlusion_band: pixels within this distance of a discontinuity are in the mask
            (doubled for the DTU layout's twice-as-large depth).
        occlusion_sources: occlusion is tested in this many nearest views (by the angle
            between optical axes; 4, the sources of an MVSNet test).
        thin_rods: number of thin rods per scene.
        thin_width: rod diameter in pixels at the rod's depth.
        specular_strength: peak highlight added to the colour (0-1 scale).
        specular_shininess: Blinn-Phong exponent (higher: smaller, more view-dependent).
        specular_threshold: mask where the highlight exceeds this (0-1 scale).
        exposure_gain: per-view gain ``exp(U(-g, g))``.
        exposure_white_balance: per-view, per-channel factor ``exp(U(-w, w))``.
    """

    textureless_patches: int = 3
    textureless_radius: float = 0.12
    repetitive_patches: int = 2
    repetitive_radius: float = 0.14
    repetitive_period: float = 0.08
    repetitive_contrast: float = 0.8
    occluders: int = 2
    occlusion_band: int = 1
    occlusion_sources: int = 4
    thin_rods: int = 4
    thin_width: float = 1.5
    specular_strength: float = 0.7
    specular_shininess: float = 300.0
    specular_threshold: float = 0.05
    exposure_gain: float = 0.3
    exposure_white_balance: float = 0.1

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.type == "int":
                if isinstance(value, bool) or not isinstance(value, int | np.integer):
                    raise ValueError(
                        f"phenomena setting {f.name}: expected an integer, got {value!r}"
                    )
                if value < 0:
                    raise ValueError(f"phenomena setting {f.name}: must be >= 0, got {value}")
            else:
                if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
                    raise ValueError(
                        f"phenomena setting {f.name}: expected a number, got {value!r}"
                    )
                if not np.isfinite(value) or value < 0:
                    raise ValueError(
                        f"phenomena setting {f.name}: must be a finite number >= 0, got {value}"
                    )
        positive = ("textureless_radius", "repetitive_radius", "repetitive_period", "thin_width")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(
                    f"phenomena setting {name}: must be > 0, got {getattr(self, name)}"
                )
        if self.occlusion_sources < 1:
            raise ValueError(
                f"phenomena setting occlusion_sources: must be >= 1, got {self.occlusion_sources}"
            )
        if self.repetitive_contrast > 1:
            raise ValueError(
                "phenomena setting repetitive_contrast: must be <= 1, got "
                f"{self.repetitive_contrast}"
            )

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> PhenomenaSettings:
        """Settings from ``{name: value}`` (strings are converted); unknown names are an
        error that lists the known ones."""
        fields = {f.name: f for f in dataclasses.fields(cls)}
        kwargs: dict[str, Any] = {}
        for key, value in values.items():
            if key not in fields:
                raise ValueError(f"unknown phenomena setting {key!r} (known: {', '.join(fields)})")
            if isinstance(value, str):
                kind = int if fields[key].type == "int" else float
                try:
                    value = kind(value)
                except ValueError:
                    what = "an integer" if kind is int else "a number"
                    raise ValueError(
                        f"phenomena setting {key}: expected {what}, got {value!r}"
                    ) from None
            kwargs[key] = value
        return cls(**kwargs)

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)


def parse_phenomena(spec: str | Iterable[str] | None) -> tuple[str, ...]:
    """``"all"``, ``"textureless,thin"`` or a sequence of names, as a tuple in
    :data:`PHENOMENA` order (``()`` for ``None``, ``""`` or ``"none"``)."""
    if spec is None:
        return ()
    items = spec.split(",") if isinstance(spec, str) else list(spec)
    names = {str(x).strip().lower() for x in items if str(x).strip()}
    names.discard("none")
    if "all" in names:
        return PHENOMENA
    unknown = sorted(names - set(PHENOMENA))
    if unknown:
        raise ValueError(
            f"unknown phenomena {unknown} (expected a comma-separated list of "
            f"{', '.join(PHENOMENA)}, or 'all')"
        )
    return tuple(p for p in PHENOMENA if p in names)


@dataclass
class ScenePhenomena:
    """What the phenomena put into one scan.

    Attributes:
        names: the phenomena, in :data:`PHENOMENA` order.
        settings: their strengths.
        rod_ids: object indices of the thin rods.
        gains: :math:`(V, 3)` per-view colour factors (ones without ``exposure``).
        info: JSON-ready description for ``synth.json``.
    """

    names: tuple[str, ...]
    settings: PhenomenaSettings
    rod_ids: np.ndarray
    gains: np.ndarray
    info: dict[str, Any]


def _stream(seed: int, scan: int, phenomenon: str) -> np.random.Generator:
    return np.random.default_rng([seed, scan, 1000 + PHENOMENA.index(phenomenon)])


def _reference_hits(scene: Scene, rig: Rig, rng: np.random.Generator, count: int, fill: float):
    """Hits of ``count`` random reference pixels in the central ``fill`` of the image."""
    H, W = rig.size
    u = rng.uniform((1 - fill) / 2, (1 + fill) / 2, size=count) * (W - 1)
    v = rng.uniform((1 - fill) / 2, (1 + fill) / 2, size=count) * (H - 1)
    return cast(scene, rig.K[0], rig.cam_from_world[0], np.stack([u, v], axis=1))


def _patches(
    scene: Scene,
    rig: Rig,
    rng: np.random.Generator,
    count: int,
    radius: float,
    avoid: np.ndarray,
    taken: list[tuple[np.ndarray, float]],
) -> tuple[Patches, np.ndarray]:
    """Up to ``count`` balls centred on surface points the reference sees (not on the
    objects ``avoid``), ``radius`` image widths wide at their depth and apart from each
    other and from the balls ``taken`` (which grows); returns the patches and the depth of
    each centre."""
    hits = _reference_hits(scene, rig, rng, 8 * count, fill=0.7)
    focal = float(rig.K[0, 0, 0])
    centers: list[np.ndarray] = []
    radii: list[float] = []
    depths: list[float] = []
    for i in range(len(hits.depth)):
        if len(centers) == count:
            break
        if hits.depth[i] <= 0 or np.isin(hits.object_ids[i], avoid):
            continue
        c, r = hits.points[i], radius * rig.size[1] * hits.depth[i] / focal
        if all(np.linalg.norm(c - c2) >= r + r2 for c2, r2 in taken):
            taken.append((c, r))
            centers.append(c)
            radii.append(r)
            depths.append(hits.depth[i])
    shaped = np.array(centers).reshape(-1, 3)
    return Patches(shaped, np.array(radii)), np.array(depths)


def _mesh_along(mesh: o3d.geometry.TriangleMesh, direction: np.ndarray, at: np.ndarray):
    """``mesh`` (built along +z) turned to ``direction`` and moved to ``at``."""
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, direction)
    angle = float(np.arccos(np.clip(z @ direction, -1.0, 1.0)))
    R = rotation(axis, angle) if np.linalg.norm(axis) > 1e-9 else np.eye(3)
    mesh.rotate(R, center=np.zeros(3))
    mesh.translate(at)
    return mesh


def _rig_frame(rig: Rig) -> tuple[np.ndarray, float, float, float, np.ndarray]:
    """Camera centres in the rig frame, the focal length, the half field of view
    tangents, and world_from_rig."""
    rig_from_world = np.linalg.inv(rig.world_from_rig)
    centers = rig.centers @ rig_from_world[:3, :3].T + rig_from_world[:3, 3]
    K = rig.K[0]
    H, W = rig.size
    return centers, float(K[0, 0]), (W / 2) / K[0, 0], (H / 2) / K[1, 1], rig.world_from_rig


def _add_rods(
    rng: np.random.Generator, rig: Rig, settings: PhenomenaSettings, min_wavelength: float
) -> tuple[list[SceneObject], list[dict[str, Any]]]:
    centers, focal, half_w, half_h, world = _rig_frame(rig)
    target_z = float(np.linalg.norm(rig.target - rig.centers[0]))
    objects, info = [], []
    for _ in range(settings.thin_rods):
        z = rng.uniform(500.0, max(520.0, min(target_z + 60.0, 740.0)))
        radius = settings.thin_width / 2 * z / focal
        angle = rng.uniform(0, np.pi)
        direction = np.array([np.cos(angle), np.sin(angle), rng.uniform(-0.2, 0.2)])
        direction /= np.linalg.norm(direction)
        at = _frustum_point(rng, z, half_w, half_h, fill=0.6)
        texture = random_texture(rng, min_wavelength)
        if not _clear_of_cameras(at, radius, centers, axis=direction):
            continue
        mesh = o3d.geometry.TriangleMesh.create_cylinder(radius, 3000.0, resolution=16)
        mesh = _mesh_along(mesh, direction, at)
        mesh.transform(world)
        objects.append(SceneObject(ROD, mesh, texture))
        info.append(
            {
                "point": (world[:3, :3] @ at + world[:3, 3]).tolist(),
                "direction": (world[:3, :3] @ direction).tolist(),
                "radius": float(radius),
            }
        )
    return objects, info


def _add_occluders(
    rng: np.random.Generator, rig: Rig, settings: PhenomenaSettings, min_wavelength: float
) -> list[SceneObject]:
    centers, _, half_w, half_h, world = _rig_frame(rig)
    objects = []
    for _ in range(settings.occluders):
        extent = rng.uniform(30.0, 80.0, size=3)
        z = rng.uniform(470.0 + extent.max(), 560.0 + extent.max())
        at = _frustum_point(rng, z, half_w, half_h, fill=0.7)
        R = random_rotation(rng)
        texture = random_texture(rng, min_wavelength)
        if not _clear_of_cameras(at, float(np.linalg.norm(extent)) / 2, centers):
            continue
        box = o3d.geometry.TriangleMesh.create_box(*extent)
        box.translate(-extent / 2)
        box.rotate(R, center=np.zeros(3))
        box.translate(at)
        box.transform(world)
        objects.append(SceneObject(OCCLUDER, box, texture))
    return objects


def _colour(rng: np.random.Generator) -> np.ndarray:
    hue, sat, val = rng.uniform(0, 1), rng.uniform(0.3, 0.8), rng.uniform(0.4, 0.6)
    return np.array(colorsys.hsv_to_rgb(hue, sat, val))


def add_phenomena(
    scene: Scene,
    rig: Rig,
    names: Sequence[str],
    settings: PhenomenaSettings,
    seed: int,
    scan: int,
    min_wavelength: float,
) -> tuple[Scene, ScenePhenomena]:
    """``scene`` with the phenomena ``names`` put in (a new :class:`Scene`; the base
    scene's objects keep their indices), and what was put in."""
    names = parse_phenomena(names)
    info: dict[str, Any] = {}
    extra: list[SceneObject] = []
    appearance: dict[str, Any] = {}
    axes = rig.cam_from_world[0, :2, :3]  # the reference's x and y axes in the world
    if "occlusion" in names:
        extra += _add_occluders(_stream(seed, scan, "occlusion"), rig, settings, min_wavelength)
        info["occluders"] = sum(o.kind == OCCLUDER for o in extra)
    if "thin" in names:
        rods, rod_info = _add_rods(_stream(seed, scan, "thin"), rig, settings, min_wavelength)
        extra += rods
        info["thin_rods"] = rod_info
    objects = list(scene.objects) + extra
    rod_ids = np.array([i for i, o in enumerate(objects) if o.kind == ROD], dtype=np.int64)
    geometry = Scene(objects, scene.lightings)
    taken: list[tuple[np.ndarray, float]] = []

    def place(
        kind: str, count: int, radius: float
    ) -> tuple[np.random.Generator, Patches, np.ndarray]:
        """The stream of phenomenon ``kind`` and ``count`` patches of ``radius`` placed with
        it, apart from those already ``taken``."""
        rng = _stream(seed, scan, kind)
        patches, depth = _patches(geometry, rig, rng, count, radius, rod_ids, taken)
        return rng, patches, depth

    if "textureless" in names:
        _, patches, _ = place(
            "textureless", settings.textureless_patches, settings.textureless_radius
        )
        appearance["textureless"] = patches
        info["textureless_patches"] = [
            {"center": c.tolist(), "radius": float(r)}
            for c, r in zip(patches.centers, patches.radii, strict=True)
        ]
    if "repetitive" in names:
        rng, patches, depth = place(
            "repetitive", settings.repetitive_patches, settings.repetitive_radius
        )
        period = settings.repetitive_period * rig.size[1] * depth / float(rig.K[0, 0, 0])
        colours = (
            np.stack([_colour(rng) for _ in range(len(depth))]) if len(depth) else np.zeros((0, 3))
        )
        appearance.update(
            repetitive=patches,
            pattern_axes=axes.copy(),
            pattern_waves=2 * np.pi / period,
            pattern_colours=colours,
            pattern_contrast=settings.repetitive_contrast,
        )
        info["repetitive_patches"] = [
            {"center": c.tolist(), "radius": float(r), "period_mm": float(p)}
            for c, r, p in zip(patches.centers, patches.radii, period, strict=True)
        ]
    if "specular" in names:
        rng = _stream(seed, scan, "specular")
        hits = _reference_hits(geometry, rig, rng, 16, fill=0.5)
        if not (hits.depth > 0).any():
            raise RuntimeError("the reference sees no surface near its centre (generator bug)")
        first = int(np.argmax((hits.depth > 0) & ~np.isin(hits.object_ids, rod_ids)))
        point, normal = hits.points[first], hits.normals[first]
        view = rig.centers[0] - point
        view /= np.linalg.norm(view)
        light = 2 * (normal @ view) * normal - view  # mirror: the highlight is at `point`
        appearance.update(
            specular_light=light / np.linalg.norm(light),
            specular_strength=settings.specular_strength,
            specular_shininess=settings.specular_shininess,
        )
        info["specular_light"] = appearance["specular_light"].tolist()
    gains = np.ones((rig.num_views, 3))
    if "exposure" in names:
        rng = _stream(seed, scan, "exposure")
        g = np.exp(rng.uniform(-settings.exposure_gain, settings.exposure_gain, size=rig.num_views))
        w = settings.exposure_white_balance
        wb = np.exp(rng.uniform(-w, w, size=(rig.num_views, 3)))
        gains = g[:, None] * wb
        info["exposure"] = {
            "gain": g.tolist(),
            "white_balance": wb.tolist(),
            "factor": gains.tolist(),
        }
    new = Scene(
        objects,
        scene.lightings,
        Appearance(**appearance) if appearance else None,
        _raycaster=geometry.raycaster,
    )
    return new, ScenePhenomena(names, settings, rod_ids, gains, info)


def nearest_views(rig: Rig, count: int) -> list[list[int]]:
    """For each view, the ``count`` other views whose optical axes are closest in angle."""
    axes = rig.cam_from_world[:, 2, :3]
    cos = axes @ axes.T
    out = []
    for v in range(rig.num_views):
        order = [int(j) for j in np.argsort(-cos[v], kind="stable") if j != v]
        out.append(order[:count])
    return out


def _dilate(mask: np.ndarray, radius: int) -> np.ndarray:
    """Binary dilation by a disc of ``radius`` pixels."""
    if radius <= 0:
        return mask.copy()
    H, W = mask.shape
    padded = np.pad(mask, radius)
    out = np.zeros_like(mask)
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            if dx * dx + dy * dy <= radius * radius:
                out |= padded[radius + dy : radius + dy + H, radius + dx : radius + dx + W]
    return out


def discontinuities(depth: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """Pixels with a 4-neighbour on another object (or on nothing) whose depth differs by
    more than :data:`DISCONTINUITY` of the nearer one (both sides of the edge)."""
    out = np.zeros(depth.shape, dtype=bool)
    for axis in (0, 1):
        a = [slice(None), slice(None)]
        b = [slice(None), slice(None)]
        a[axis], b[axis] = slice(None, -1), slice(1, None)
        da, db = depth[tuple(a)], depth[tuple(b)]
        ia, ib = ids[tuple(a)], ids[tuple(b)]
        near = np.minimum(np.where(da > 0, da, np.inf), np.where(db > 0, db, np.inf))
        step = (ia != ib) & (np.abs(da - db) > DISCONTINUITY * near)
        out[tuple(a)] |= step
        out[tuple(b)] |= step
    return out


def occluded(
    points: np.ndarray, depths: Sequence[np.ndarray], Ks: np.ndarray, Es: np.ndarray
) -> np.ndarray:
    """:math:`(H, W)` whether each world point :math:`(H, W, 3)` projects inside one of
    the views (``depths[j]``, ``Ks[j]``, ``Es[j]``) onto a surface nearer than itself."""
    H, W = points.shape[:2]
    flat = points.reshape(-1, 3)
    hit = np.isfinite(flat).all(axis=1)
    out = np.zeros(len(flat), dtype=bool)
    p = flat[hit]
    for depth, K, E in zip(depths, Ks, Es, strict=True):
        cam = p @ E[:3, :3].T + E[:3, 3]
        uvw = cam @ K.T
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.round(uvw[:, 0] / uvw[:, 2])
            v = np.round(uvw[:, 1] / uvw[:, 2])
        h, w = depth.shape
        inside = (cam[:, 2] > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
        d = np.zeros(len(p))
        d[inside] = depth[v[inside].astype(int), u[inside].astype(int)]
        out[np.flatnonzero(hit)[inside & (d > 0) & (d < (1 - OCCLUDED) * cam[:, 2])]] = True
    return out.reshape(H, W)


def view_masks(
    scene: Scene,
    phen: ScenePhenomena,
    hits: Hits,
    shape: tuple[int, int],
    center: np.ndarray,
    others: tuple[Sequence[np.ndarray], np.ndarray, np.ndarray],
    band: int,
) -> dict[str, np.ndarray]:
    """The masks :math:`(H, W)` of one view from its pixel-centre ``hits``.

    Args:
        scene: the scene with its phenomena.
        phen: what was put in.
        hits: the view's hits at the pixel centres of the depth map (row-major).
        shape: ``(H, W)`` of that depth map.
        center: the camera centre (world).
        others: depth maps, ``K`` and ``cam_from_world`` (at the same resolution) of the
            views occlusion is tested in.
        band: the occlusion band in pixels of this depth map.
    """
    H, W = shape
    hit = (hits.depth > 0).reshape(H, W)
    points = hits.points.reshape(H, W, 3)
    app = scene.appearance
    out: dict[str, np.ndarray] = {}
    for name in phen.names:
        if name == "textureless":
            assert app is not None and app.textureless is not None
            m = app.textureless.inside(hits.points)
            if app.repetitive is not None:
                m &= ~app.repetitive.inside(hits.points)
            mask = m.reshape(H, W)
        elif name == "repetitive":
            assert app is not None and app.repetitive is not None
            mask = app.repetitive.inside(hits.points).reshape(H, W)
        elif name == "occlusion":
            depth = hits.depth.reshape(H, W)
            edges = _dilate(discontinuities(depth, hits.object_ids.reshape(H, W)), band)
            mask = edges | occluded(points, *others)
        elif name == "thin":
            mask = np.isin(hits.object_ids, phen.rod_ids).reshape(H, W)
        elif name == "specular":
            assert app is not None
            highlight = app.specular(hits.points, hits.normals, center)
            mask = (highlight > phen.settings.specular_threshold).reshape(H, W)
        else:  # exposure: the whole view is affected
            mask = np.ones((H, W), dtype=bool)
        out[name] = mask & hit
    return out


def centre_hits(hits: Hits, H: int, W: int, step: int) -> Hits:
    """The hits of every ``step``-th pixel of an :math:`(H, W)` grid of hits."""

    def take(a: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(a.reshape(H, W, *a.shape[1:])[::step, ::step]).reshape(
            -1, *a.shape[1:]
        )

    return Hits(take(hits.depth), take(hits.points), take(hits.normals), take(hits.object_ids))


__all__ = [
    "OCCLUDER",
    "PHENOMENA",
    "ROD",
    "PhenomenaSettings",
    "ScenePhenomena",
    "add_phenomena",
    "centre_hits",
    "discontinuities",
    "nearest_views",
    "occluded",
    "parse_phenomena",
    "view_masks",
]
