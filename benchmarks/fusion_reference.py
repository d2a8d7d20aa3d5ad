"""ICG-MVSNet's DTU dynamic fusion ("dypcd") in the official script's op structure, for
side-by-side benchmarks against ``mvskit.dynamic_dtu``.

Deliberate reference structure: this module repeats, on purpose, what mvskit does in
vectorised form (:mod:`mvskit.fusion.consistency`, :mod:`mvskit.fusion.loop`,
:mod:`mvskit.io.ply`), written the way the official ``test_dtu_dypcd.py`` is organised
as ``../shared/reference/fusion_eval/SPEC.md`` describes it, so that a benchmark measures
the same work the official code does. The code is ours; what follows the official is
the order and kind of operations:

- the scene is read from the MVSNet output folder; for every reference view its camera,
  image (PIL, divided by 255), depth and confidence PFM are read, and for every source
  of every reference its camera and depth PFM are read again from disk (the official
  script caches nothing);
- one source at a time over the full image: back-projection with float32 ``inv()`` and
  float32 camera products applied in float64 (``np.vstack``, ``np.matmul``), the source
  position cast to float32 for ``cv2.remap(INTER_LINEAR)``, the return trip, the
  reprojected depth and pixel cast to float32, a z of exactly 0 raised by 1e-5;
- for every source, one full-image boolean mask per level ``i = 1..10``
  (``err_c < i / 2`` and ``err_d < log10(max(i, 1.05)) / 1000``), summed per level into
  ``int32`` vote maps; the reprojected depth zeroed outside the level-10 mask;
- the geometric mask ``N_10 >= 11`` or'ed with ``N_i >= i`` for each level; the photometric
  mask ``confidence > conf``; the fused depth ``(sum + ref) / (N_10 + 1)``, the raw depth
  where ``confidence > 0.75``;
- the photo, geo and final masks written as 0/255 PNG files (PIL);
- the points back-projected per view, colours as ``(img * 255).astype(uint8)``, all views
  concatenated; then the PLY body is built the official way, one Python tuple per point
  (``np.array([tuple(v) for v in all_xyz], dtype=...)`` for positions and colours), the
  two record arrays merged field by field into one, and written with ``plyfile``.

The masks and points equal mvskit's (``mvskit.fusion.loop`` is the tested executable
specification of the same numerics); the benchmark checks it on every run.
"""

from __future__ import annotations

import math
import re
import time
from pathlib import Path

import cv2
import numpy as np
from PIL import Image
from plyfile import PlyData, PlyElement

#: the official DTU constants: levels s..e-1, pixel base, relative base, override
LEVEL_START, LEVEL_END = 1, 11
DIST_BASE, REL_DIFF_BASE = 1 / 2, 1 / 1000
KEEP_CONFIDENT = 0.75


def read_pfm(path: Path) -> np.ndarray:
    """A PFM file as the official reader returns it: (H, W) float32, flipped upright."""
    with open(path, "rb") as f:
        header = f.readline().decode("latin-1").rstrip()
        if header not in ("Pf", "PF"):
            raise ValueError(f"{path}: not a PFM file (header {header!r})")
        m = re.match(r"^(\d+)\s(\d+)\s$", f.readline().decode("latin-1"))
        if m is None:
            raise ValueError(f"{path}: malformed PFM size line")
        width, height = int(m.group(1)), int(m.group(2))
        scale = float(f.readline().decode("latin-1").rstrip())
        endian = "<" if scale < 0 else ">"
        data = np.fromfile(f, endian + "f")
    shape = (height, width, 3) if header == "PF" else (height, width)
    return np.flipud(np.reshape(data, shape))


def read_camera(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """``(K, cam_from_world)`` float32 from lines 7-9 and 1-4 of an MVSNet cam file."""
    with open(path) as f:
        lines = [line.rstrip() for line in f]
    extrinsics = np.array(" ".join(lines[1:5]).split(), dtype=np.float32).reshape(4, 4)
    intrinsics = np.array(" ".join(lines[7:10]).split(), dtype=np.float32).reshape(3, 3)
    return intrinsics, extrinsics


def read_pairs(path: Path) -> list[tuple[int, list[int]]]:
    """``(ref, sources)`` per view of a pair file (scores ignored, empty lists skipped)."""
    pairs = []
    with open(path) as f:
        for _ in range(int(f.readline())):
            ref = int(f.readline().rstrip())
            srcs = [int(x) for x in f.readline().rstrip().split()[1::2]]
            if srcs:
                pairs.append((ref, srcs))
    return pairs


def read_img(folder: Path, view: int) -> np.ndarray:
    """The view's image as float32 RGB in [0, 1] (PIL), as the official ``read_img``."""
    for suffix in (".jpg", ".png"):
        path = folder / f"{view:08d}{suffix}"
        if path.is_file():
            return np.array(Image.open(path), dtype=np.float32) / 255.0
    raise FileNotFoundError(f"{folder}: no image for view {view}")


def save_mask(path: Path, mask: np.ndarray) -> None:
    Image.fromarray(mask.astype(np.uint8) * 255).save(path)


def reproject_with_depth(depth_ref, K_ref, E_ref, depth_src, K_src, E_src):
    """The official full-image round trip, float32 matrices applied in float64."""
    height, width = depth_ref.shape
    x_ref, y_ref = np.meshgrid(np.arange(0, width), np.arange(0, height))
    x_ref, y_ref = x_ref.reshape([-1]), y_ref.reshape([-1])
    xyz_ref = np.matmul(
        np.linalg.inv(K_ref),
        np.vstack((x_ref, y_ref, np.ones_like(x_ref))) * depth_ref.reshape([-1]),
    )
    xyz_src = np.matmul(
        np.matmul(E_src, np.linalg.inv(E_ref)), np.vstack((xyz_ref, np.ones_like(x_ref)))
    )[:3]
    proj_src = np.matmul(K_src, xyz_src)
    xy_src = proj_src[:2] / proj_src[2:3]
    x_src = xy_src[0].reshape([height, width]).astype(np.float32)
    y_src = xy_src[1].reshape([height, width]).astype(np.float32)
    sampled = cv2.remap(depth_src, x_src, y_src, interpolation=cv2.INTER_LINEAR)
    xyz_src = np.matmul(
        np.linalg.inv(K_src),
        np.vstack((xy_src, np.ones_like(x_ref))) * sampled.reshape([-1]),
    )
    back_in_ref = np.matmul(
        np.matmul(E_ref, np.linalg.inv(E_src)), np.vstack((xyz_src, np.ones_like(x_ref)))
    )[:3]
    d_reproj = back_in_ref[2].reshape([height, width]).astype(np.float32)
    proj_back = np.matmul(K_ref, back_in_ref)
    proj_back[2:3][proj_back[2:3] == 0] += 0.00001
    xy_reprojected = proj_back[:2] / proj_back[2:3]
    x_reprojected = xy_reprojected[0].reshape([height, width]).astype(np.float32)
    y_reprojected = xy_reprojected[1].reshape([height, width]).astype(np.float32)
    return d_reproj, x_reprojected, y_reprojected, x_src, y_src


def check_geometric_consistency(depth_ref, K_ref, E_ref, depth_src, K_src, E_src):
    """One mask per level, the level-10 mask, and the reprojected depth zeroed outside it."""
    height, width = depth_ref.shape
    x_ref, y_ref = np.meshgrid(np.arange(0, width), np.arange(0, height))
    d_reproj, x_back, y_back, x2d_src, y2d_src = reproject_with_depth(
        depth_ref, K_ref, E_ref, depth_src, K_src, E_src
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        dist = np.sqrt((x_back - x_ref) ** 2 + (y_back - y_ref) ** 2)
        abs_err = np.abs(d_reproj - depth_ref)
        rel_err = abs_err / depth_ref
    masks = []
    mask = None
    for i in range(LEVEL_START, LEVEL_END):
        mask = np.logical_and(
            dist < i * DIST_BASE,
            rel_err < math.log10(max(i, 1.05)) * REL_DIFF_BASE,
        )
        masks.append(mask)
    assert mask is not None
    d_reproj[~mask] = 0
    return masks, mask, d_reproj, x2d_src, y2d_src


def filter_depth(
    scene: str | Path,
    ply_path: str | Path,
    conf: float = 0.55,
    refs: list[int] | None = None,
    mask_dir: str | Path | None = None,
    timing: dict[str, float] | None = None,
) -> dict[str, np.ndarray]:
    """Fuses the views ``refs`` (default all) of an MVSNet output folder into
    ``ply_path`` the official way; returns the final masks and the PLY records.

    ``timing``, when given, receives the seconds spent in the per-source consistency
    checks (``checks``) and in building and writing the PLY body (``ply``)."""
    clock = {"checks": 0.0, "ply": 0.0}
    scene = Path(scene)
    mask_folder = Path(mask_dir) if mask_dir is not None else scene / "mask"
    mask_folder.mkdir(parents=True, exist_ok=True)
    pairs = read_pairs(scene / "pair.txt")
    if refs is not None:
        wanted = set(refs)
        pairs = [p for p in pairs if p[0] in wanted]
    positions: list[np.ndarray] = []
    colours: list[np.ndarray] = []
    finals: list[np.ndarray] = []
    for ref_view, src_views in pairs:
        K_ref, E_ref = read_camera(scene / "cams" / f"{ref_view:08d}_cam.txt")
        ref_img = read_img(scene / "images", ref_view)
        ref_depth = read_pfm(scene / "depth_est" / f"{ref_view:08d}.pfm")
        confidence = read_pfm(scene / "confidence" / f"{ref_view:08d}.pfm")
        photo_mask = confidence > conf
        started = time.perf_counter()
        reprojected_depths = []
        votes_last = 0
        level_votes = [0] * (LEVEL_END - LEVEL_START)
        for src_view in src_views:
            K_src, E_src = read_camera(scene / "cams" / f"{src_view:08d}_cam.txt")
            src_depth = read_pfm(scene / "depth_est" / f"{src_view:08d}.pfm")
            masks, geo_mask, d_reproj, _, _ = check_geometric_consistency(
                ref_depth, K_ref, E_ref, src_depth, K_src, E_src
            )
            votes_last = votes_last + geo_mask.astype(np.int32)
            for i in range(LEVEL_START, LEVEL_END):
                level_votes[i - LEVEL_START] = level_votes[i - LEVEL_START] + masks[
                    i - LEVEL_START
                ].astype(np.int32)
            reprojected_depths.append(d_reproj)
        clock["checks"] += time.perf_counter() - started
        geo_mask = votes_last >= LEVEL_END
        for i in range(LEVEL_START, LEVEL_END):
            geo_mask = np.logical_or(geo_mask, level_votes[i - LEVEL_START] >= i)
        fused_depth = (sum(reprojected_depths) + ref_depth) / (votes_last + 1)
        keep = confidence > KEEP_CONFIDENT
        fused_depth[keep] = ref_depth[keep]
        final_mask = np.logical_and(photo_mask, geo_mask)
        save_mask(mask_folder / f"{ref_view:08d}_photo.png", photo_mask)
        save_mask(mask_folder / f"{ref_view:08d}_geo.png", geo_mask)
        save_mask(mask_folder / f"{ref_view:08d}_final.png", final_mask)
        height, width = fused_depth.shape[:2]
        x, y = np.meshgrid(np.arange(0, width), np.arange(0, height))
        keep_px = final_mask
        x, y, depth = x[keep_px], y[keep_px], fused_depth[keep_px]
        color = ref_img[keep_px]
        xyz_ref = np.matmul(np.linalg.inv(K_ref), np.vstack((x, y, np.ones_like(x))) * depth)
        xyz_world = np.matmul(np.linalg.inv(E_ref), np.vstack((xyz_ref, np.ones_like(x))))[:3]
        positions.append(xyz_world.transpose((1, 0)))
        colours.append((color * 255).astype(np.uint8))
        finals.append(final_mask)
    started = time.perf_counter()
    all_xyz = np.concatenate(positions, axis=0)
    all_rgb = np.concatenate(colours, axis=0)
    xyz_records = np.array(
        [tuple(v) for v in all_xyz], dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")]
    )
    rgb_records = np.array(
        [tuple(v) for v in all_rgb], dtype=[("red", "u1"), ("green", "u1"), ("blue", "u1")]
    )
    records = np.empty(len(xyz_records), xyz_records.dtype.descr + rgb_records.dtype.descr)
    for part in (xyz_records, rgb_records):
        for prop in part.dtype.names or ():
            records[prop] = part[prop]
    el = PlyElement.describe(records, "vertex")
    PlyData([el]).write(str(ply_path))
    clock["ply"] += time.perf_counter() - started
    if timing is not None:
        timing.update(clock)
    return {"final_masks": np.stack(finals), "vertex": records}
