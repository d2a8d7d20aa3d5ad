"""Conversion of a COLMAP sparse model and its images to the MVSNet test layout.

- Cameras: pinhole models (``SIMPLE_PINHOLE``, ``PINHOLE``, and distortion models whose
  distortion is exactly zero) convert directly; the principal point moves by -0.5 px from
  COLMAP's pixel convention (top-left pixel centre at 0.5) to mvskit's (at 0). Distorted
  models are refused with a message saying to undistort first, unless ``undistort=True``
  (``SIMPLE_RADIAL``, ``RADIAL``, ``OPENCV``, ``FULL_OPENCV`` through ``cv2.undistort``'s
  maps, ``OPENCV_FISHEYE`` through ``cv2.fisheye``), which writes undistorted images and the
  pinhole camera OpenCV chose for them (no invalid border).
- Depth range of each view: the z-depths of the 3-D points it observes, from the
  ``p_low``-th to the ``p_high``-th percentile, widened by ``margin`` (a fraction) on each
  side; written as ``DEPTH_MIN DEPTH_INTERVAL NUM_DEPTH DEPTH_MAX`` with
  ``interval = (max - min) / (NUM_DEPTH - 1)``.
- Sources: by the triangulation-angle score (:mod:`mvskit.colmap.views`) over shared
  points, best first.
- Views are numbered in the order of the image names; ``views.json`` maps them back.

The output folder is built in a temporary folder and renamed into place, so a failure
half-way leaves no output.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from mvskit.colmap.model import ColmapCamera, ColmapModel, find_model, read_model
from mvskit.colmap.views import select_sources, view_scores
from mvskit.io.cam import write_cam
from mvskit.io.errors import DataError, MissingFileError
from mvskit.io.folder import atomic_folder
from mvskit.io.image import read_image, write_image
from mvskit.io.pair import write_pair

PINHOLE = {"SIMPLE_PINHOLE", "PINHOLE"}
#: perspective models with lens distortion: pinhole when every coefficient is zero
PERSPECTIVE = {"SIMPLE_RADIAL", "RADIAL", "OPENCV", "FULL_OPENCV"}
#: models OpenCV can undistort (fisheye models are never pinhole, even without distortion)
UNDISTORTABLE = PERSPECTIVE | {"OPENCV_FISHEYE"}
MIN_POINTS = 5


@dataclass(frozen=True)
class ConvertedView:
    """One written view: its id, image name, depth range and how it was obtained."""

    view: int
    name: str
    depth_min: float
    depth_max: float
    num_points: int
    sources: tuple[int, ...]


def _intrinsics(cam: ColmapCamera) -> tuple[np.ndarray, np.ndarray]:
    """``(K in COLMAP's pixel convention, OpenCV distortion coefficients)``."""
    p = cam.params
    m = cam.model
    if m == "SIMPLE_PINHOLE":
        f, cx, cy = p
        return np.array([[f, 0, cx], [0, f, cy], [0, 0, 1.0]]), np.zeros(0)
    if m == "PINHOLE":
        fx, fy, cx, cy = p
        return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]), np.zeros(0)
    if m in ("SIMPLE_RADIAL", "RADIAL"):
        f, cx, cy, *k = p
        dist = np.array([k[0], k[1] if len(k) > 1 else 0.0, 0.0, 0.0])
        return np.array([[f, 0, cx], [0, f, cy], [0, 0, 1.0]]), dist
    fx, fy, cx, cy, *d = p
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]), np.array(d)


def _names(params: np.ndarray, model: str) -> str:
    labels = {
        "SIMPLE_RADIAL": ["k"],
        "RADIAL": ["k1", "k2"],
        "OPENCV": ["k1", "k2", "p1", "p2"],
        "OPENCV_FISHEYE": ["k1", "k2", "k3", "k4"],
        "FULL_OPENCV": ["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"],
    }.get(model, [])
    skip = (
        3 if model in ("SIMPLE_RADIAL", "RADIAL", "SIMPLE_RADIAL_FISHEYE", "RADIAL_FISHEYE") else 4
    )
    extra = params[skip:]
    if labels:
        return ", ".join(f"{n}={v:.4g}" for n, v in zip(labels, extra))
    return ", ".join(f"{v:.4g}" for v in extra)


def _camera_plan(cam: ColmapCamera, undistort: bool, model_file: Path):
    """``(K of the written image (mvskit convention), undistortion maps or None)``."""
    K, dist = _intrinsics(cam) if cam.model in PINHOLE | UNDISTORTABLE else (None, None)
    pinhole = cam.model in PINHOLE or (
        cam.model in PERSPECTIVE and dist is not None and not np.any(dist != 0)
    )
    if pinhole:
        assert K is not None
        K = K.copy()
        K[0, 2] -= 0.5
        K[1, 2] -= 0.5
        return K, None
    if not undistort or cam.model not in UNDISTORTABLE:
        how = " or pass --undistort to undistort with OpenCV" if cam.model in UNDISTORTABLE else ""
        raise DataError(
            model_file,
            f"camera {cam.id} uses the distorted {cam.model} model "
            f"({_names(cam.params, cam.model)}); MVSNet cameras are pinhole: undistort the "
            "images first (colmap image_undistorter --output_type COLMAP) and convert the "
            f"undistorted model{how}",
        )
    assert K is not None and dist is not None
    K_cv = K.copy()
    K_cv[0, 2] -= 0.5
    K_cv[1, 2] -= 0.5
    size = (cam.width, cam.height)
    if cam.model == "OPENCV_FISHEYE":
        D = dist.reshape(4, 1)
        K_new = cv2.fisheye.estimateNewCameraMatrixForUndistortRectify(
            K_cv, D, size, np.eye(3), balance=0.0
        )
        maps = cv2.fisheye.initUndistortRectifyMap(K_cv, D, np.eye(3), K_new, size, cv2.CV_32FC1)
    else:
        K_new, _ = cv2.getOptimalNewCameraMatrix(K_cv, dist, size, 0.0, size)
        maps = cv2.initUndistortRectifyMap(K_cv, dist, None, K_new, size, cv2.CV_32FC1)
    return np.asarray(K_new, dtype=np.float64), maps


def _find_images(model_dir: Path, root: Path, images: str | os.PathLike[str] | None) -> Path:
    if images is not None:
        folder = Path(images)
        if not folder.is_dir():
            raise MissingFileError(folder, "image folder not found")
        return folder
    for folder in (
        root / "images",
        model_dir.parent / "images",
        model_dir.parent.parent / "images",
    ):
        if folder.is_dir():
            return folder
    raise MissingFileError(root / "images", "image folder not found (pass --images)")


def colmap_to_mvs(
    colmap_dir: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    *,
    images: str | os.PathLike[str] | None = None,
    undistort: bool = False,
    percentiles: tuple[float, float] = (1.0, 99.0),
    margin: float = 0.1,
    num_depth: int = 192,
    max_sources: int = 10,
    theta0: float = 5.0,
    sigma1: float = 1.0,
    sigma2: float = 10.0,
    overwrite: bool = False,
) -> list[ConvertedView]:
    """Converts ``colmap_dir`` (a model folder, or a folder with ``sparse/`` or
    ``sparse/0/`` and ``images/``) into an MVSNet scan folder ``out_dir`` with
    ``images/``, ``cams/``, ``pair.txt`` and ``views.json``. Returns one record per view.

    Raises:
        MissingFileError: no model, or a listed image is missing.
        DataError: a distorted camera without ``undistort``, an image observing too few
            points to estimate its depth range, malformed model files.
        FileExistsError: ``out_dir`` exists and ``overwrite`` is false.
    """
    lo_p, hi_p = percentiles
    if not 0 <= lo_p < hi_p <= 100:
        raise ValueError(f"percentiles must satisfy 0 <= low < high <= 100, got {percentiles}")
    if not 0 <= margin < 1:
        raise ValueError(f"margin must be in [0, 1), got {margin}")
    if num_depth < 2:
        raise ValueError(f"num_depth must be at least 2, got {num_depth}")
    root = Path(colmap_dir)
    model_dir, ext = find_model(root)
    model: ColmapModel = read_model(model_dir, ext)
    if not model.images:
        raise DataError(model_dir / f"images{ext}", "the model has no registered image")
    image_dir = _find_images(model_dir, root, images)
    cam_file = model_dir / f"cameras{ext}"
    plans = {cid: _camera_plan(cam, undistort, cam_file) for cid, cam in model.cameras.items()}

    order = sorted(model.images.values(), key=lambda i: i.name)
    index = {img.id: v for v, img in enumerate(order)}
    point_ids = sorted(model.points)
    xyz = np.array([model.points[p].xyz for p in point_ids]).reshape(-1, 3)
    vis = np.zeros((len(point_ids), len(order)), dtype=bool)
    for row, pid in enumerate(point_ids):
        for iid in model.points[pid].image_ids:
            if int(iid) in index:
                vis[row, index[int(iid)]] = True

    ranges = []
    extrinsics = []
    for v, img in enumerate(order):
        E = img.cam_from_world
        if abs(np.linalg.norm(img.qvec) - 1.0) > 1e-3:
            raise DataError(
                model_dir / f"images{ext}",
                f"image {img.id} ({img.name}): the "
                f"quaternion has norm {np.linalg.norm(img.qvec):.4g}, expected 1",
            )
        extrinsics.append(E)
        seen = xyz[vis[:, v]]
        z = (seen @ E[:3, :3].T + E[:3, 3])[:, 2] if len(seen) else np.zeros(0)
        z = z[z > 0]
        if len(z) < MIN_POINTS:
            raise DataError(
                model_dir / f"points3D{ext}",
                f"image {img.id} ({img.name}) observes {len(z)} points in front of "
                f"it; at least {MIN_POINTS} are needed to estimate its depth range",
            )
        lo = float(np.percentile(z, lo_p)) * (1 - margin)
        hi = float(np.percentile(z, hi_p)) * (1 + margin)
        ranges.append((lo, hi, len(z)))

    centers = np.array([-E[:3, :3].T @ E[:3, 3] for E in extrinsics])
    pairs = select_sources(view_scores(centers, xyz, vis, theta0, sigma1, sigma2), max_sources)

    result = []
    with atomic_folder(out_dir, overwrite=overwrite) as tmp:
        mapping = []
        for v, img in enumerate(order):
            source = image_dir / img.name
            if not source.is_file():
                raise MissingFileError(source, f"image of COLMAP image {img.id} not found")
            K, maps = plans[img.camera_id]
            cam = model.cameras[img.camera_id]
            suffix = source.suffix.lower() or ".png"
            target = tmp / "images" / f"{v:08d}{suffix}"
            if maps is None:
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(source, target)
            else:
                pixels = read_image(source)
                if pixels.shape[:2] != (cam.height, cam.width):
                    raise DataError(
                        source,
                        f"image is {pixels.shape[0]}x{pixels.shape[1]}, "
                        f"camera {cam.id} is {cam.height}x{cam.width}",
                    )
                out = cv2.remap(pixels, maps[0], maps[1], cv2.INTER_LINEAR)
                write_image(target, out)
            lo, hi, count = ranges[v]
            write_cam(
                tmp / "cams" / f"{v:08d}_cam.txt",
                K,
                extrinsics[v],
                lo,
                (hi - lo) / (num_depth - 1),
                num_depth,
                hi,
            )
            mapping.append(
                {
                    "view": v,
                    "name": img.name,
                    "colmap_image_id": img.id,
                    "colmap_camera_id": img.camera_id,
                }
            )
            result.append(ConvertedView(v, img.name, lo, hi, count, pairs[v].sources))
        write_pair(tmp / "pair.txt", pairs)
        (tmp / "views.json").write_text(json.dumps(mapping, indent=1) + "\n", encoding="utf-8")
    return result
