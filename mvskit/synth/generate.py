"""``mvskit.synth.generate``: synthetic datasets with exact ground truth.

Output (``OUT``)::

    synth.json                         parameters and per-view depth ranges
    lists/all.txt, train.txt, val.txt  scan lists (the last ~20 % of scans are val)
    mvs/scan<k>/images/<view:08d>.png  MVSNet test layout, one per scan
    mvs/scan<k>/cams/<view:08d>_cam.txt
    mvs/scan<k>/pair.txt
    mvs/scan<k>/depths/<view:08d>.pfm  exact z-depth (mm) at pixel centres
    mvs/scan<k>/masks/<view:08d>.png   255 where a surface was hit
    dtu/Cameras/pair.txt               DTU training layout (shared rig, as in DTU)
    dtu/Cameras/train/<view:08d>_cam.txt              K at 1/4 of the images
    dtu/Rectified/scan<k>_train/rect_<view+1:03d>_<light>_r5000.png
    dtu/Depths_raw/scan<k>/depth_map_<view:04d>.pfm   exact depth at 2x the images
    dtu/Depths_raw/scan<k>/depth_visual_<view:04d>.png
    dtu/Depths/scan<k>_train/depth_map_<view:04d>.pfm at 1/4 of the images
    points/scan<k>.ply                 ground-truth cloud: every view's surface points

With ``phenomena`` (see :mod:`mvskit.synth.phenomena`), one boolean mask per phenomenon
and view beside the depth maps, 0/255 PNG at the depth's resolution::

    mvs/scan<k>/masks/<phenomenon>/<view:08d>.png              H x W
    dtu/Depths_raw/scan<k>/masks/<phenomenon>/<view:08d>.png   2H x 2W

Every scan shares one rig (as DTU's scans do); scenes differ. Scan ``k``'s scene, images,
depth maps and cameras depend only on ``seed`` and ``k``; the pair files and the DTU
cameras are computed over all scans. The whole folder is written atomically.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from mvskit.colmap.views import select_sources, view_scores
from mvskit.evaluation.phenomena import phenomenon_mask_path
from mvskit.io.cam import write_cam
from mvskit.io.folder import atomic_folder
from mvskit.io.image import write_image, write_mask
from mvskit.io.lists import write_list
from mvskit.io.pair import ViewPair, write_pair
from mvskit.io.pfm import write_pfm
from mvskit.io.ply import write_ply
from mvskit.synth.phenomena import (
    PhenomenaSettings,
    ScenePhenomena,
    add_phenomena,
    centre_hits,
    nearest_views,
    parse_phenomena,
    view_masks,
)
from mvskit.synth.render import Hits, cast, pixel_grid, render_images
from mvskit.synth.rig import Rig, dtu_like_rig
from mvskit.synth.scene import Scene, random_scene

#: Test-layout images use this light index when the scene has that many (DTU's choice).
TEST_LIGHT = 3
NUM_DEPTH = 192
MARGIN = 0.05


@dataclass(frozen=True)
class SynthDataset:
    """Where :func:`generate` put things.

    Attributes:
        root: the output folder.
        mvs: root of the MVSNet test layout (``build_dataset("mvsnet", mvs)``).
        dtu: root of the DTU training layout (``build_dataset("dtu_train", dtu)``).
        scans: scan names, e.g. ``["scan1", "scan2"]``.
        rig: the cameras.
    """

    root: Path
    mvs: Path
    dtu: Path
    scans: list[str]
    rig: Rig

    def list_file(self, split: str = "all") -> Path:
        """``lists/<split>.txt`` (``all``, ``train`` or ``val``)."""
        return self.root / "lists" / f"{split}.txt"

    def cloud(self, scan: str) -> Path:
        return self.root / "points" / f"{scan}.ply"


@dataclass
class _View:
    images: list[np.ndarray]
    depth: np.ndarray  # (H, W) float32
    raw: np.ndarray  # (2H, 2W) float32
    points: np.ndarray  # (H, W, 3) world points, nan where nothing was hit
    hits: Hits | None = None  # the raw depth's hits (2H x 2W), kept for the phenomena
    masks: dict[str, np.ndarray] | None = None  # phenomenon -> (H, W)
    raw_masks: dict[str, np.ndarray] | None = None  # phenomenon -> (2H, 2W)


def _raw_K(K: np.ndarray) -> np.ndarray:
    K2 = K.copy()
    K2[:2] *= 2.0  # strided convention: raw pixel 2i is image pixel i
    return K2


def _render_view(
    scene: Scene, rig: Rig, v: int, supersample: int, gain: np.ndarray | None, keep_hits: bool
) -> _View:
    """View ``v`` of ``rig``: its images, its depth at the image size and at twice that
    (the raw depth), and the ray hits where masks are to be made of them."""
    K, E = rig.K[v], rig.cam_from_world[v]
    H, W = rig.size
    hits = cast(scene, _raw_K(K), E, pixel_grid(2 * H, 2 * W))
    raw = hits.depth.reshape(2 * H, 2 * W).astype(np.float32)
    points = hits.points.reshape(2 * H, 2 * W, 3)[::2, ::2]
    images = render_images(scene, K, E, (H, W), supersample, gain=gain)
    return _View(
        images,
        np.ascontiguousarray(raw[::2, ::2]),
        raw,
        np.ascontiguousarray(points),
        hits if keep_hits else None,
    )


def _phenomenon_masks(
    scene: Scene, phen: ScenePhenomena, rig: Rig, frames: list[_View], neighbours: list[list[int]]
) -> None:
    """Fills each frame's masks, at the image size and at the raw depth's twice that."""
    H, W = rig.size
    band = phen.settings.occlusion_band
    for v, frame in enumerate(frames):
        assert frame.hits is not None
        others = neighbours[v]
        E = rig.cam_from_world
        center = rig.centers[v]
        frame.masks = view_masks(
            scene,
            phen,
            centre_hits(frame.hits, 2 * H, 2 * W, 2),
            (H, W),
            center,
            ([frames[j].depth for j in others], rig.K[others], E[others]),
            band,
        )
        frame.raw_masks = view_masks(
            scene,
            phen,
            frame.hits,
            (2 * H, 2 * W),
            center,
            (
                [frames[j].raw for j in others],
                np.stack([_raw_K(rig.K[j]) for j in others]),
                E[others],
            ),
            2 * band,
        )
        frame.hits = None


def _depth_line(lo: float, hi: float) -> tuple[float, float, int, float]:
    dmin = float(np.floor(lo * (1 - MARGIN)))
    dmax = float(np.ceil(hi * (1 + MARGIN)))
    return dmin, (dmax - dmin) / (NUM_DEPTH - 1), NUM_DEPTH, dmax


def _tracks(rig: Rig, views: list[_View], step: int) -> tuple[np.ndarray, np.ndarray]:
    """Surface points sampled on a grid of every view, with the views that see them."""
    pts, vis_rows = [], []
    for v, view in enumerate(views):
        sample = view.points[::step, ::step].reshape(-1, 3)
        sample = sample[np.isfinite(sample).all(axis=1)]
        seen = np.zeros((len(sample), rig.num_views), dtype=bool)
        for j, other in enumerate(views):
            E, K = rig.cam_from_world[j], rig.K[j]
            cam = sample @ E[:3, :3].T + E[:3, 3]
            uvw = cam @ K.T
            u = np.round(uvw[:, 0] / uvw[:, 2]).astype(int)
            w = np.round(uvw[:, 1] / uvw[:, 2]).astype(int)
            H, W = other.depth.shape
            inside = (cam[:, 2] > 0) & (u >= 0) & (u < W) & (w >= 0) & (w < H)
            d = np.zeros(len(sample))
            d[inside] = other.depth[w[inside], u[inside]]
            seen[:, j] = inside & (np.abs(d - cam[:, 2]) < 0.01 * cam[:, 2])
        seen[:, v] = True
        pts.append(sample)
        vis_rows.append(seen)
    return np.concatenate(pts), np.concatenate(vis_rows)


def _write_cloud(path: Path, views: list[_View], light: int, voxel: float) -> int:
    pts = np.concatenate([v.points.reshape(-1, 3) for v in views])
    rgb = np.concatenate([v.images[light].reshape(-1, 3) for v in views])
    ok = np.isfinite(pts).all(axis=1)
    pts, rgb = pts[ok], rgb[ok]
    _, keep = np.unique(np.floor(pts / voxel).astype(np.int64), axis=0, return_index=True)
    keep.sort()
    pts, rgb = pts[keep], rgb[keep]
    write_ply(path, pts, rgb)
    return len(pts)


def generate(
    out_dir: str | os.PathLike[str],
    scenes: int = 2,
    views: int = 5,
    size: tuple[int, int] = (64, 80),
    seed: int = 0,
    *,
    lights: int = 7,
    image_format: str = "png",
    supersample: int = 2,
    phenomena: str | Iterable[str] = (),
    phenomena_settings: PhenomenaSettings | Mapping[str, Any] | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> SynthDataset:
    """Renders ``scenes`` random scenes seen by ``views`` cameras of ``size`` ``(H, W)``.

    Args:
        out_dir: output folder (see the module docstring for its layout); it must not
            exist unless ``overwrite``.
        lights: lighting variants per view in the DTU layout (DTU has 7); the test layout
            uses variant 3 (or the last one when there are fewer).
        image_format: ``"png"`` (lossless) or ``"jpg"`` (quality 95, the names the
            official loaders look for).
        supersample: rays per pixel side for the colours (depth is exact at the centres).
        phenomena: failure cases of MVS to put into every scene, with a mask each (see
            :mod:`mvskit.synth.phenomena`): names of
            :data:`~mvskit.evaluation.phenomena.PHENOMENA`, a comma-separated string, or
            ``"all"``. Without any, the output is what it was before they existed.
        phenomena_settings: their strengths (:class:`PhenomenaSettings`, or a mapping of
            its field names to values); the defaults are documented there.
        progress: show a progress bar on stderr.
    """
    H, W = (int(s) for s in size)
    if scenes < 1 or views < 2 or H < 8 or W < 8:
        raise ValueError(
            f"need scenes >= 1, views >= 2 and a size of at least 8x8, got "
            f"scenes={scenes}, views={views}, size={H}x{W}"
        )
    if lights < 1:
        raise ValueError(f"lights must be at least 1, got {lights}")
    if image_format not in ("png", "jpg"):
        raise ValueError(f"image_format must be 'png' or 'jpg', got {image_format!r}")
    names_p = parse_phenomena(phenomena)
    if phenomena_settings is None:
        settings = PhenomenaSettings()
    elif isinstance(phenomena_settings, PhenomenaSettings):
        settings = phenomena_settings
    else:
        settings = PhenomenaSettings.from_mapping(phenomena_settings)
    out = Path(out_dir)
    rig = dtu_like_rig(np.random.default_rng([seed, 2**31]), views, (H, W))
    focal = float(rig.K[:, 0, 0].mean())
    distance = float(np.linalg.norm(rig.target - rig.centers[0]))
    footprint = distance / focal  # mm per pixel at the target
    names = [f"scan{k + 1}" for k in range(scenes)]
    test_light = min(TEST_LIGHT, lights - 1)
    neighbours = nearest_views(rig, min(settings.occlusion_sources, views - 1))
    bar = tqdm(total=scenes * views, desc="synth", unit="view", disable=not progress)
    with atomic_folder(out, overwrite=overwrite, command="synth") as tmp:
        # Each scan is written as soon as it is rendered; only its depth ranges and its
        # share of the pair scores are kept, so memory does not grow with the scene count.
        # pair.txt and the DTU layout's shared cameras need every scan and come last.
        objects: dict[str, list[str]] = {}
        ranges: dict[str, list[tuple[float, float]]] = {}
        counts: dict[str, int] = {}
        total_scores = np.zeros((views, views))
        scan_phenomena: dict[str, dict[str, Any]] = {}
        for k, name in enumerate(names):
            rng = np.random.default_rng([seed, k])
            scene = random_scene(
                rng, rig, min_wavelength=max(2.0, 3.0 * footprint), num_lights=lights
            )
            phen = None
            if names_p:
                scene, phen = add_phenomena(
                    scene, rig, names_p, settings, seed, k, max(2.0, 3.0 * footprint)
                )
            frames = []
            for v in range(views):
                gain = phen.gains[v] if phen is not None and "exposure" in phen.names else None
                frames.append(
                    _render_view(scene, rig, v, supersample, gain, keep_hits=phen is not None)
                )
                bar.update(1)
            if phen is not None:
                _phenomenon_masks(scene, phen, rig, frames, neighbours)
                scan_phenomena[name] = {
                    **phen.info,
                    "mask_pixels": {
                        p: [int(f.masks[p].sum()) for f in frames if f.masks is not None]
                        for p in phen.names
                    },
                }
            for v, f in enumerate(frames):
                if not (f.depth > 0).any():
                    raise RuntimeError(f"{name}: view {v} sees no surface (generator bug)")
            pts, vis = _tracks(rig, frames, step=max(1, min(H, W) // 16))
            total_scores += view_scores(rig.centers, pts, vis)
            objects[name] = [o.kind for o in scene.objects]
            ranges[name] = [
                (float(f.depth[f.depth > 0].min()), float(f.depth.max())) for f in frames
            ]
            _write_mvs_scan(tmp / "mvs" / name, rig, frames, ranges[name], test_light, image_format)
            _write_dtu_scan(tmp / "dtu", name, rig, frames)
            counts[name] = _write_cloud(
                tmp / "points" / f"{name}.ply", frames, test_light, voxel=footprint / 2
            )
        bar.close()
        pairs = select_sources(total_scores, max_sources=min(10, views - 1))
        if any(not p.sources for p in pairs):
            raise RuntimeError("a view shares no surface with any other (generator bug)")
        for name in names:
            write_pair(tmp / "mvs" / name / "pair.txt", pairs)
        _write_dtu_cameras(tmp / "dtu", rig, names, ranges, pairs)
        n_val = max(1, round(0.2 * scenes)) if scenes > 1 else 0
        write_list(tmp / "lists" / "all.txt", names)
        write_list(tmp / "lists" / "train.txt", names[: scenes - n_val] or names)
        write_list(tmp / "lists" / "val.txt", names[scenes - n_val :] or names)
        info: dict[str, Any] = {
            "generator": "mvskit.synth",
            "version": 1,
            "seed": seed,
            "scenes": scenes,
            "views": views,
            "size": [H, W],
            "lights": lights,
            "test_light": test_light,
            "units": "mm",
            "image_format": image_format,
            "supersample": supersample,
            "target_world": rig.target.tolist(),
            "pixel_footprint_mm": footprint,
            "scans": {
                n: {
                    "objects": objects[n],
                    "depth_range_per_view": ranges[n],
                    "cloud_points": counts[n],
                }
                for n in names
            },
        }
        if names_p:
            info["phenomena"] = {
                "names": list(names_p),
                "settings": settings.to_dict(),
                "occlusion_views": neighbours,
                "masks": [
                    "mvs/<scan>/masks/<phenomenon>/<view:08d>.png",
                    "dtu/Depths_raw/<scan>/masks/<phenomenon>/<view:08d>.png",
                ],
            }
            for n in names:
                info["scans"][n]["phenomena"] = scan_phenomena[n]
        (tmp / "synth.json").write_text(json.dumps(info, indent=1) + "\n")
    return SynthDataset(out, out / "mvs", out / "dtu", names, rig)


def _write_mvs_scan(
    scan: Path,
    rig: Rig,
    frames: list[_View],
    ranges: list[tuple[float, float]],
    light: int,
    image_format: str,
) -> None:
    """One scan of the MVSNet test layout, without its pair.txt."""
    for v, frame in enumerate(frames):
        stem = f"{v:08d}"
        write_image(scan / "images" / f"{stem}.{image_format}", frame.images[light])
        write_cam(
            scan / "cams" / f"{stem}_cam.txt",
            rig.K[v],
            rig.cam_from_world[v],
            *_depth_line(*ranges[v]),
        )
        write_pfm(scan / "depths" / f"{stem}.pfm", frame.depth)
        write_mask(scan / "masks" / f"{stem}.png", frame.depth > 0)
        for name, mask in (frame.masks or {}).items():
            write_mask(phenomenon_mask_path(scan, name, v), mask)


def _write_dtu_scan(root: Path, name: str, rig: Rig, frames: list[_View]) -> None:
    """One scan's images and depth maps in the DTU training layout."""
    H, W = rig.size
    for v, frame in enumerate(frames):
        for light, image in enumerate(frame.images):
            write_image(
                root / "Rectified" / f"{name}_train" / f"rect_{v + 1:03d}_{light}_r5000.png",
                image,
            )
        raw = root / "Depths_raw" / name
        write_pfm(raw / f"depth_map_{v:04d}.pfm", frame.raw)
        write_mask(raw / f"depth_visual_{v:04d}.png", frame.raw > 0)
        for phenomenon, mask in (frame.raw_masks or {}).items():
            write_mask(phenomenon_mask_path(raw, phenomenon, v), mask)
        low = root / "Depths" / f"{name}_train"
        quarter = frame.depth[::4, ::4][: H // 4, : W // 4]
        write_pfm(low / f"depth_map_{v:04d}.pfm", quarter)
        write_mask(low / f"depth_visual_{v:04d}.png", quarter > 0)


def _write_dtu_cameras(
    root: Path,
    rig: Rig,
    names: list[str],
    ranges: dict[str, list[tuple[float, float]]],
    pairs: list[ViewPair],
) -> None:
    """The DTU layout's pair.txt and cameras, shared by every scan (their depth ranges
    cover all of them)."""
    write_pair(root / "Cameras" / "pair.txt", pairs)
    for v in range(rig.num_views):
        lo = min(ranges[n][v][0] for n in names)
        hi = max(ranges[n][v][1] for n in names)
        K4 = rig.K[v].copy()
        K4[:2] /= 4.0  # the stored training cameras belong to a quarter of the image
        write_cam(
            root / "Cameras" / "train" / f"{v:08d}_cam.txt",
            K4,
            rig.cam_from_world[v],
            *_depth_line(lo, hi),
        )
