"""The DTU point-cloud evaluation in the op structure of the official Python port
(DTUeval-python, ``--mode pcd``), for side-by-side benchmarks against ``mvskit eval dtu``.

Deliberate reference structure: this module repeats, on purpose, what
:mod:`mvskit.evaluation.dtu` computes, organised the way the official script is as
``../shared/reference/fusion_eval/SPEC.md`` (section c) describes it. The code is ours;
what follows the official is the order and kind of operations:

1. the prediction PLY is read with open3d (float64) and put in the shuffled order;
2. thinning: a scikit-learn ``NearestNeighbors(algorithm="kd_tree")`` is fitted on the
   shuffled points, ``radius_neighbors`` gives every point's neighbours within the
   spacing (one index array per point), and a Python loop over the points keeps a point
   still present and removes its neighbours;
3. ``ObsMask<scan>_10.mat`` is loaded with ``scipy.io.loadmat``; BB is cast to float32,
   the inbound box ``[BB_min - patch, BB_max + 2 patch)`` and the ``np.around`` voxel
   test pick the in-mask points;
4. the ground-truth PLY is read with open3d; the engine is refitted on it and
   ``kneighbors(k=1)`` gives every in-mask point's distance; accuracy is the mean of those
   below ``max_dist`` (larger ones dropped);
5. ``Plane<scan>.mat`` is loaded; ground-truth points with ``P . [q, 1] > 0`` are kept;
   the engine is refitted on the inbound points and ``kneighbors`` gives their
   distances; completeness is the mean below ``max_dist``; overall the mean of the two;
6. the two visualisation clouds (``vis_XXX_d2s.ply``, ``vis_XXX_s2d.ply``) are coloured
   and written with open3d, as the official script always does.

Where scikit-learn is not installed (it is no mvskit dependency), SciPy's ``cKDTree``
(``query_ball_point`` and ``query``) stands in, which is faster than the official's
engine; :data:`KD_BACKEND` says which one runs.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import open3d as o3d
from scipy.io import loadmat

try:  # the official engine
    from sklearn.neighbors import NearestNeighbors

    KD_BACKEND = "scikit-learn kd_tree (as the official script)"
except ImportError:  # pragma: no cover - depends on the environment
    NearestNeighbors = None
    KD_BACKEND = "scipy cKDTree (scikit-learn not installed; faster than the official engine)"


class _Engine:
    """A fit / radius_neighbors / kneighbors engine over sklearn or SciPy."""

    def __init__(self, radius: float, threads: int) -> None:
        self.radius, self.threads = radius, threads
        if NearestNeighbors is not None:
            self.nn = NearestNeighbors(
                n_neighbors=1, radius=radius, algorithm="kd_tree", n_jobs=threads
            )
        self.tree: Any = None

    def fit(self, points: np.ndarray) -> None:
        if NearestNeighbors is not None:
            self.nn.fit(points)
        else:
            from scipy.spatial import cKDTree

            self.tree = cKDTree(points)

    def radius_neighbors(self, queries: np.ndarray) -> Any:
        if NearestNeighbors is not None:
            return self.nn.radius_neighbors(queries, radius=self.radius, return_distance=False)
        return self.tree.query_ball_point(queries, self.radius, workers=self.threads)

    def kneighbors(self, queries: np.ndarray) -> np.ndarray:
        """:math:`(N, 1)` distances to the nearest fitted point."""
        if NearestNeighbors is not None:
            dist, _ = self.nn.kneighbors(queries, n_neighbors=1, return_distance=True)
            return dist
        dist, _ = self.tree.query(queries, k=1, workers=self.threads)
        return dist[:, None]


def _read(path: str | Path) -> np.ndarray:
    """The points of a PLY file, float64, as open3d reads them."""
    return np.asarray(o3d.io.read_point_cloud(str(path)).points)  # type: ignore[arg-type]


def _write_vis(path: Path, points: np.ndarray, colours: np.ndarray) -> None:
    cloud = o3d.geometry.PointCloud()
    cloud.points = o3d.utility.Vector3dVector(points)
    cloud.colors = o3d.utility.Vector3dVector(colours)
    o3d.io.write_point_cloud(str(path), cloud)  # type: ignore[arg-type]


def evaluate(
    pred_ply: str | Path,
    gt_ply: str | Path,
    obs_mask_mat: str | Path,
    plane_mat: str | Path,
    order: np.ndarray,
    vis_dir: str | Path,
    scan: int = 1,
    downsample: float = 0.2,
    patch: float = 60.0,
    max_dist: float = 20.0,
    vis_threshold: float = 10.0,
    threads: int = 1,
    timing: dict[str, float] | None = None,
) -> dict[str, float]:
    """Scores ``pred_ply`` the official way; ``order`` is the shuffle (the official draws
    an unseeded one). Returns accuracy, completeness, overall and the counts; ``timing``
    receives the seconds of the thinning, the two nearest-neighbour steps and the rest."""
    clock: dict[str, float] = {}
    t = time.perf_counter()
    data = _read(pred_ply)
    data = data[order]
    engine = _Engine(downsample, threads)
    engine.fit(data)
    neighbours = engine.radius_neighbors(data)
    keep = np.ones(data.shape[0], dtype=np.bool_)
    for current, idx in enumerate(neighbours):
        if keep[current]:
            keep[idx] = 0
            keep[current] = 1
    down = data[keep]
    clock["thinning"] = time.perf_counter() - t

    t = time.perf_counter()
    mat = loadmat(str(obs_mask_mat))
    obs, bb, res = mat["ObsMask"], mat["BB"], mat["Res"]
    bb = bb.astype(np.float32)
    inbound = ((down >= bb[:1] - patch) & (down < bb[1:] + patch * 2)).sum(axis=-1) == 3
    data_in = down[inbound]
    grid = np.around((data_in - bb[:1]) / res).astype(np.int32)
    grid_ok = ((grid >= 0) & (grid < np.expand_dims(obs.shape, 0))).sum(axis=-1) == 3
    grid_in = grid[grid_ok]
    in_obs = obs[grid_in[:, 0], grid_in[:, 1], grid_in[:, 2]].astype(np.bool_)
    data_in_obs = data_in[grid_ok][in_obs]
    stl = _read(gt_ply)
    clock["masks_and_reading"] = time.perf_counter() - t

    t = time.perf_counter()
    engine.fit(stl)
    d2s = engine.kneighbors(data_in_obs)
    accuracy = d2s[d2s < max_dist].mean()
    clock["d2s"] = time.perf_counter() - t

    t = time.perf_counter()
    plane = loadmat(str(plane_mat))["P"]
    stl_hom = np.concatenate([stl, np.ones_like(stl[:, :1])], -1)
    above = (plane.reshape((1, 4)) * stl_hom).sum(-1) > 0
    stl_above = stl[above]
    engine.fit(data_in)
    s2d = engine.kneighbors(stl_above)
    completeness = s2d[s2d < max_dist].mean()
    clock["s2d"] = time.perf_counter() - t

    t = time.perf_counter()
    red, green = np.array([[1.0, 0, 0]]), np.array([[0.0, 1, 0]])
    blue, white = np.array([[0.0, 0, 1]]), np.array([[1.0, 1, 1]])
    where = np.where(inbound)[0][grid_ok][in_obs]
    colour = np.tile(blue, (down.shape[0], 1))
    alpha = d2s.clip(max=vis_threshold) / vis_threshold
    colour[where] = red * alpha + white * (1 - alpha)
    colour[where[d2s[:, 0] >= max_dist]] = green
    vis = Path(vis_dir)
    _write_vis(vis / f"vis_{scan:03}_d2s.ply", down, colour)
    colour = np.tile(blue, (stl.shape[0], 1))
    alpha = s2d.clip(max=vis_threshold) / vis_threshold
    colour[np.where(above)[0]] = red * alpha + white * (1 - alpha)
    colour[np.where(above)[0][s2d[:, 0] >= max_dist]] = green
    _write_vis(vis / f"vis_{scan:03}_s2d.ply", stl, colour)
    clock["visualisation"] = time.perf_counter() - t
    if timing is not None:
        timing.update(clock)
    return {
        "accuracy": float(accuracy),
        "completeness": float(completeness),
        "overall": float((accuracy + completeness) / 2),
        "thinned": int(keep.sum()),
        "in_mask": len(data_in_obs),
        "gt_above": len(stl_above),
    }
