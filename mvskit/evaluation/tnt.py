"""Tanks and Temples evaluation: precision, recall and F-score at the scene threshold.

Convention: the public toolbox's procedure (``python_toolbox/evaluation``), ported to
current open3d, in scene units (m):

1. optional **coarse alignment**: the reconstruction's camera centres (a ``.log``
   trajectory, camera-to-world 4x4 per frame) are registered to the reference COLMAP
   centres (pre-transformed by ``<scene>_trans.txt``) with RANSAC on index
   correspondences, a similarity (0.2 max distance, 6 points, 100 000 iterations);
2. optional **ICP refinement** inside the crop volume: voxel ``tau`` with threshold
   ``80 tau``, voxel ``tau / 2`` with ``20 tau``, then all points (uniformly subsampled
   above 4 M) with ``2 tau``; similarity point-to-point. The toolbox's convergence
   arguments bind as ``relative_fitness=1e-6, relative_rmse=20, max_iteration=30``
   (its positional call), which is kept;
3. **score**: the transformed reconstruction and the ground truth are cropped
   (``<scene>.json``, an open3d ``SelectionPolygonVolume``) and voxel-downsampled at
   ``tau / 2``; precision is the fraction of reconstruction points within ``tau`` (strict)
   of the ground truth, recall the fraction of ground-truth points within ``tau`` of the
   reconstruction, F = 2PR / (P + R).

The training scenes' thresholds are in :data:`SCENE_TAU`; the test scenes are scored by
the benchmark server.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from mvskit.io import DataError, MissingFileError
from mvskit.utils.atomic import atomic_write_text

#: the toolbox's per-scene thresholds tau (m), training scenes
SCENE_TAU: dict[str, float] = {
    "Barn": 0.01,
    "Caterpillar": 0.005,
    "Church": 0.025,
    "Courthouse": 0.025,
    "Ignatius": 0.003,
    "Meetingroom": 0.01,
    "Truck": 0.005,
}

MAX_POINTS = 4_000_000


def read_log(path: str | os.PathLike[str]) -> list[np.ndarray]:
    """Reads a ``.log`` trajectory: blocks of one metadata line and a 4x4 camera-to-world
    matrix; returns the matrices (float64)."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "trajectory file not found")
    lines = [ln for ln in path.read_text().splitlines() if ln.strip()]
    if len(lines) % 5:
        raise DataError(
            path, f"{len(lines)} non-empty lines; expected blocks of 5 (metadata + 4x4)"
        )
    poses = []
    for b in range(0, len(lines), 5):
        try:
            m = np.array([[float(v) for v in lines[b + r].split()] for r in range(1, 5)])
        except ValueError:
            raise DataError(path, "expected four rows of numbers", b + 2) from None
        if m.shape != (4, 4):
            raise DataError(path, f"expected a 4x4 matrix, got {m.shape}", b + 2)
        poses.append(m)
    return poses


def write_log(path: str | os.PathLike[str], poses: list[np.ndarray]) -> Path:
    """Writes camera-to-world poses as a ``.log`` trajectory (``i i 0`` metadata lines)."""
    out = []
    for i, pose in enumerate(poses):
        out.append(f"{i} {i} 0")
        out += [" ".join(f"{v:.10f}" for v in row) for row in np.asarray(pose, np.float64)]
    atomic_write_text(path, "\n".join(out) + "\n")
    return Path(path)


def read_transform(path: str | os.PathLike[str]) -> np.ndarray:
    """A 4x4 transform from a text file (``<scene>_trans.txt``) or the toolbox's JSON
    (``{"transformation": [16 values, column-major]}``)."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "transform file not found")
    if path.suffix == ".json":
        values = np.asarray(json.loads(path.read_text())["transformation"], dtype=np.float64)
        m = values.reshape(4, 4).T
    else:
        try:
            m = np.loadtxt(path, dtype=np.float64)
        except ValueError as exc:
            raise DataError(path, f"not a whitespace-separated 4x4 matrix ({exc})") from None
    if m.shape != (4, 4):
        raise DataError(path, f"expected a 4x4 matrix, got shape {m.shape}")
    return m


def _pcd(points: np.ndarray) -> Any:
    # lazy: open3d (about 1 s and 190 MB at import) serves only these T&T steps
    import open3d as o3d

    pcd = o3d.geometry.PointCloud()
    pcd.points = o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64))
    return pcd


def _crop(pcd: Any, crop: Any | None) -> Any:
    return pcd if crop is None else crop.crop_point_cloud(pcd)


def load_crop(path: str | os.PathLike[str]) -> Any:
    """Reads a crop volume (``<scene>.json``, open3d ``SelectionPolygonVolume``)."""
    # lazy: open3d (about 1 s and 190 MB at import) serves only these T&T steps
    import open3d as o3d

    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "crop file not found")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise DataError(path, f"not JSON ({exc})") from None
    if data.get("class_name") != "SelectionPolygonVolume":
        raise DataError(path, "expected an open3d SelectionPolygonVolume (class_name)")
    return o3d.visualization.read_selection_polygon_volume(str(path))  # type: ignore[arg-type]


def trajectory_alignment(
    trajectory: list[np.ndarray],
    reference: list[np.ndarray],
    reference_to_gt: np.ndarray,
    mapping: np.ndarray | None = None,
    seed: int = 0,
) -> np.ndarray:
    """The similarity taking the reconstruction's frame to the ground truth's, from camera
    centres (RANSAC on index correspondences, as the toolbox).

    Args:
        trajectory: the reconstruction's camera-to-world poses.
        reference: the reference COLMAP poses (``<scene>_COLMAP_SfM.log``).
        reference_to_gt: ``<scene>_trans.txt``.
        mapping: for trajectories of every movie frame, the 1-based frame of each reference
            pose (``<scene>_mapping_reference.txt``, second column).
    """
    # lazy: open3d (about 1 s and 190 MB at import) serves only these T&T steps
    import open3d as o3d

    reg = o3d.pipelines.registration
    if mapping is not None:
        trajectory = [trajectory[int(m) - 1] for m in mapping]
    if len(trajectory) != len(reference):
        raise ValueError(
            f"the trajectory has {len(trajectory)} poses but the reference {len(reference)}; "
            f"they correspond by index"
        )
    src = _pcd(np.array([p[:3, 3] for p in trajectory]))
    dst = _pcd(np.array([p[:3, 3] for p in reference]))
    dst.transform(reference_to_gt)
    corres = o3d.utility.Vector2iVector(
        np.stack([np.arange(len(reference))] * 2, 1).astype(np.int32)
    )
    o3d.utility.random.seed(seed)
    result = reg.registration_ransac_based_on_correspondence(
        src,
        dst,
        corres,
        0.2,
        reg.TransformationEstimationPointToPoint(True),
        6,
        [],
        reg.RANSACConvergenceCriteria(100000, 0.999999),
    )
    return np.asarray(result.transformation)


def refine_alignment(
    recon: np.ndarray, gt: np.ndarray, init: np.ndarray, crop: Any | None, tau: float
) -> np.ndarray:
    """The toolbox's three ICP rounds (see the module notes); returns the 4x4 transform."""
    # lazy: open3d (about 1 s and 190 MB at import) serves only these T&T steps
    import open3d as o3d

    reg = o3d.pipelines.registration
    source, target = _pcd(recon), _pcd(gt)

    def prepared(pcd: Any, trans: np.ndarray, voxel: float | None) -> Any:
        p = o3d.geometry.PointCloud(pcd)
        p.transform(trans)
        p = _crop(p, crop)
        if voxel is not None:
            return p.voxel_down_sample(voxel)
        if len(p.points) > MAX_POINTS:
            return p.uniform_down_sample(round(len(p.points) / MAX_POINTS))
        return p

    trans = np.asarray(init, dtype=np.float64)
    for voxel, threshold in ((tau, 80 * tau), (tau / 2, 20 * tau), (None, 2 * tau)):
        s = prepared(source, trans, voxel)
        t = prepared(target, np.eye(4), voxel)
        result = reg.registration_icp(
            s,
            t,
            threshold,
            np.eye(4),
            reg.TransformationEstimationPointToPoint(True),
            reg.ICPConvergenceCriteria(1e-6, 20),
        )
        trans = np.asarray(result.transformation) @ trans
    return trans


@dataclass
class TnTResult:
    """Precision, recall and F-score (fractions) at ``threshold``.

    Attributes:
        counts: ``recon`` and ``gt`` points after crop and downsampling.
        transform: the 4x4 applied to the reconstruction.
        histogram: ``edges`` and the cumulative ``precision`` / ``recall`` curves over
            ``[0, 5 tau)`` in ``tau / 100`` bins.
    """

    precision: float
    recall: float
    fscore: float
    threshold: float
    counts: dict[str, int] = field(default_factory=dict)
    transform: np.ndarray = field(default_factory=lambda: np.eye(4))
    histogram: dict[str, list[float]] = field(default_factory=dict)
    seconds: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "precision": self.precision,
            "recall": self.recall,
            "fscore": self.fscore,
            "threshold": self.threshold,
            "counts": dict(self.counts),
            "transform": np.asarray(self.transform).tolist(),
            "seconds": round(self.seconds, 3),
        }


def tnt_eval(
    recon: np.ndarray,
    gt: np.ndarray,
    threshold: float,
    *,
    transform: np.ndarray | None = None,
    crop: Any | None = None,
    refine: bool = False,
    workers: int = -1,
) -> TnTResult:
    """Scores a reconstruction against the ground truth (see the module notes).

    Args:
        recon, gt: :math:`(N, 3)` and :math:`(M, 3)` points.
        threshold: tau, in the scene's unit.
        transform: 4x4 from the reconstruction's frame to the ground truth's (default
            identity, or the result of :func:`trajectory_alignment`).
        crop: a crop volume (:func:`load_crop`), or None to keep every point.
        refine: run the ICP refinement first.
    """
    if not threshold > 0:
        raise ValueError(f"threshold must be positive, got {threshold!r}")
    start = time.perf_counter()
    trans = np.eye(4) if transform is None else np.asarray(transform, dtype=np.float64)
    if trans.shape != (4, 4):
        raise ValueError(f"transform: expected a 4x4 matrix, got {trans.shape}")
    if refine:
        trans = refine_alignment(recon, gt, trans, crop, threshold)
    s = _pcd(recon)
    s.transform(trans)
    s = _crop(s, crop).voxel_down_sample(threshold / 2)
    t = _crop(_pcd(gt), crop).voxel_down_sample(threshold / 2)
    sp, tp = np.asarray(s.points), np.asarray(t.points)
    counts = {"recon": len(sp), "gt": len(tp)}
    if len(sp) == 0 or len(tp) == 0:
        return TnTResult(0.0, 0.0, 0.0, threshold, counts, trans, {}, time.perf_counter() - start)
    d_prec, _ = cKDTree(tp).query(sp, k=1, workers=workers)
    d_rec, _ = cKDTree(sp).query(tp, k=1, workers=workers)
    precision = float((d_prec < threshold).mean())
    recall = float((d_rec < threshold).mean())
    fscore = 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0
    bins = np.arange(0, threshold * 5, threshold / 100)
    h_p, edges = np.histogram(d_prec, bins)
    h_r, _ = np.histogram(d_rec, bins)
    histogram = {
        "edges": edges.tolist(),
        "precision": (np.cumsum(h_p) / len(d_prec)).tolist(),
        "recall": (np.cumsum(h_r) / len(d_rec)).tolist(),
    }
    return TnTResult(
        precision, recall, fscore, threshold, counts, trans, histogram, time.perf_counter() - start
    )


@dataclass(frozen=True)
class TnTSceneFiles:
    """A toolbox scene folder ``<dir>/<Scene>``: ``<Scene>.ply`` (ground truth) and,
    when present, ``<Scene>.json`` (crop), ``<Scene>_trans.txt``,
    ``<Scene>_COLMAP_SfM.log`` and ``<Scene>_mapping_reference.txt``."""

    scene: str
    gt: Path
    crop: Path | None
    trans: Path | None
    colmap_log: Path | None
    mapping: Path | None

    @classmethod
    def find(cls, folder: str | os.PathLike[str]) -> TnTSceneFiles:
        folder = Path(folder)
        scene = folder.name
        gt = folder / f"{scene}.ply"
        if not gt.is_file():
            raise MissingFileError(gt, f"ground truth of scene {scene} not found")
        opt = lambda name: (folder / name) if (folder / name).is_file() else None  # noqa: E731
        return cls(
            scene,
            gt,
            opt(f"{scene}.json"),
            opt(f"{scene}_trans.txt"),
            opt(f"{scene}_COLMAP_SfM.log"),
            opt(f"{scene}_mapping_reference.txt"),
        )


def read_mapping(path: str | os.PathLike[str]) -> np.ndarray:
    """The 1-based movie frame of every reference pose (``*_mapping_reference.txt``)."""
    lines = Path(path).read_text().split("\n")
    try:
        n = int(lines[0])
        rows = [[int(v) for v in lines[2 + i].split()] for i in range(n)]
    except (ValueError, IndexError):
        raise DataError(path, "expected N, the frame count, then N rows 'i frame'") from None
    return np.array([r[1] for r in rows])
