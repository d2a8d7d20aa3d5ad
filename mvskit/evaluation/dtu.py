"""DTU point-cloud evaluation: accuracy, completeness and overall (mm).

Convention: the protocol of the DTU MATLAB code as its Python port (DTUeval-python, mode
``pcd``) runs it, in mm:

1. the prediction is thinned to a minimum spacing of ``downsample`` (0.2 mm), visiting
   points in a random order (:mod:`mvskit.evaluation.thinning`);
2. with an observation mask: the thinned points inside ``[BB_min - patch, BB_max +
   2 patch)`` (the official asymmetric box, ``patch`` = 60 mm, BB in float32) are the
   "inbound" points, and those whose voxel ``round((p - BB_min) / Res)`` (half to even)
   lies in the grid and is set in ``ObsMask`` are the "in mask" points;
3. **accuracy** is the mean distance from each in-mask point to its nearest ground-truth
   point, over distances below ``max_dist`` (20 mm; larger ones are dropped, not clamped);
4. **completeness** is the mean distance from each ground-truth point above the plane
   (``P . [q, 1] > 0``) to its nearest inbound point, over distances below ``max_dist``;
5. **overall** is their mean.

Without an observation mask every thinned point is inbound and in the mask; without a
plane every ground-truth point counts.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mvskit.evaluation.spatial import grid_nearest, kd_tree, morton_order
from mvskit.evaluation.thinning import thin_points, thinning_order
from mvskit.io import DataError, MissingFileError
from mvskit.io.ply import write_ply


@dataclass
class ObsMask:
    """A DTU observation mask: ``mask`` :math:`(X, Y, Z)` voxels of size ``res`` (bool, or
    any numeric type with nonzero meaning observed) whose voxel 0 is centred on ``bb[0]``
    (``bb`` :math:`(2, 3)`: min and max corner)."""

    mask: np.ndarray
    bb: np.ndarray
    res: float

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> ObsMask:
        """Reads ``ObsMask<scan>_10.mat`` (variables ``ObsMask``, ``BB``, ``Res``)."""
        data = _loadmat(path, ("ObsMask", "BB", "Res"))
        # MATLAB logicals load as uint8 0/1: kept as they are (a 0.2 mm mask is hundreds
        # of MB), only the voxels looked up are turned into bools
        mask = np.asarray(data["ObsMask"])
        if mask.dtype.kind not in "biuf":
            raise DataError(path, f"ObsMask: expected a logical or numeric array, got {mask.dtype}")
        bb = np.asarray(data["BB"], dtype=np.float64)
        res = np.asarray(data["Res"], dtype=np.float64).reshape(-1)
        if mask.ndim != 3 or bb.shape != (2, 3) or res.size != 1 or not res[0] > 0:
            raise DataError(
                path,
                f"expected ObsMask (X, Y, Z), BB (2, 3) and a positive scalar Res, got "
                f"{mask.shape}, {bb.shape} and {res.tolist()}",
            )
        return cls(mask, bb, float(res[0]))


def load_plane(path: str | os.PathLike[str]) -> np.ndarray:
    """Reads ``Plane<scan>.mat`` (variable ``P``, 4 values) as float64 :math:`(4,)`."""
    plane = np.asarray(_loadmat(path, ("P",))["P"], dtype=np.float64).reshape(-1)
    if plane.shape != (4,):
        raise DataError(path, f"expected P with 4 values, got shape {plane.shape}")
    return plane


def _loadmat(path: str | os.PathLike[str], keys: tuple[str, ...]) -> dict[str, Any]:
    # lazy: scipy.io is needed only to read the official ObsMask .mat files
    from scipy.io import loadmat

    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "MATLAB file not found")
    try:
        data = loadmat(str(path))
    except (ValueError, NotImplementedError, OSError) as exc:
        raise DataError(path, f"cannot read the MATLAB file ({exc})") from None
    missing = [k for k in keys if k not in data]
    if missing:
        raise DataError(path, f"lacks the variables {missing} (expected {list(keys)})")
    return data


@dataclass
class DTUResult:
    """Accuracy, completeness and overall in mm, with the counts behind them.

    Attributes:
        counts: ``pred`` (input points), ``thinned``, ``inbound``, ``in_mask``,
            ``acc_used`` (in mask and below ``max_dist``), ``gt``, ``gt_above``,
            ``comp_used``.
        seconds: wall time of the evaluation.
        d2s, s2d: with ``keep_distances``, the distances of the in-mask points and of the
            ground-truth points above the plane.
        pred_index, gt_index: with ``keep_distances``, which input points ``d2s`` and
            ``s2d`` belong to; thinned: the indices of the thinned prediction.
    """

    accuracy: float
    completeness: float
    overall: float
    counts: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0
    d2s: np.ndarray | None = None
    s2d: np.ndarray | None = None
    pred_index: np.ndarray | None = None
    gt_index: np.ndarray | None = None
    thinned: np.ndarray | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "accuracy": self.accuracy,
            "completeness": self.completeness,
            "overall": self.overall,
            "counts": dict(self.counts),
            "seconds": round(self.seconds, 3),
        }


def _nearest(
    tree_points: np.ndarray, queries: np.ndarray, max_dist: float, workers: int
) -> np.ndarray:
    """Distance of each query to its nearest tree point (``inf`` from ``max_dist`` on); both
    sets should be spatially coherent (Morton order) for speed."""
    if len(queries) == 0:
        return np.zeros(0)
    if len(tree_points) == 0:
        return np.full(len(queries), np.inf)
    # two passes: the many close points first, in a grid of cells of edge max_dist / 20
    # (1 mm) where each finds its neighbour in its own cell or the next; the few farther
    # ones (outliers) are searched again with a KD-tree up to max_dist. Each found distance
    # is the same exact nearest distance either way.
    near = max_dist / 20
    dist = grid_nearest(tree_points, queries, near, workers)
    tree = None
    if dist is None:  # a grid too large for its keys
        tree = kd_tree(tree_points)
        dist, _ = tree.query(queries, k=1, distance_upper_bound=near, workers=workers)
    far = np.flatnonzero(np.isinf(dist))
    if len(far):
        tree = kd_tree(tree_points) if tree is None else tree
        bound = np.nextafter(max_dist, np.inf)  # distances >= max_dist are dropped anyway
        dist[far], _ = tree.query(queries[far], k=1, distance_upper_bound=bound, workers=workers)
    return dist


def _all_columns(flags: np.ndarray) -> np.ndarray:
    """``flags.all(axis=1)`` for :math:`(N, 3)` bools (column ANDs are much faster)."""
    return flags[:, 0] & flags[:, 1] & flags[:, 2]


def _in_order(values: np.ndarray, position: np.ndarray, n: int) -> np.ndarray:
    """``values`` sorted by their distinct ``position`` in ``range(n)`` (no sort needed)."""
    present = np.zeros(n, dtype=bool)
    present[position] = True
    placed = np.empty(n, dtype=values.dtype)
    placed[position] = values
    return placed[present]


def _mean_below(d: np.ndarray, max_dist: float) -> tuple[float, int]:
    used = d < max_dist
    n = int(used.sum())
    return (float(d[used].mean()) if n else float("nan")), n


def dtu_eval(
    pred: np.ndarray,
    gt: np.ndarray,
    *,
    obs_mask: ObsMask | None = None,
    plane: np.ndarray | None = None,
    downsample: float = 0.2,
    max_dist: float = 20.0,
    patch: float = 60.0,
    order: np.ndarray | None = None,
    seed: int | None = 0,
    workers: int = -1,
    keep_distances: bool = False,
) -> DTUResult:
    """Scores a predicted cloud against the ground truth (see the module notes).

    Args:
        pred: :math:`(N, 3)` predicted points (mm).
        gt: :math:`(M, 3)` ground-truth points (DTU's ``stl*_total.ply``, already thinned).
        obs_mask: the scan's observation mask (None: no masking).
        plane: the scan's plane ``P`` (None: every ground-truth point counts).
        downsample: thinning spacing (mm); 0 or None disables thinning.
        max_dist: distances from this on are dropped.
        patch: margin of the inbound box.
        order: the thinning order (a permutation of ``range(N)``); default a permutation
            from ``seed`` (the official script draws an unseeded one).
        workers: KD-tree query threads (-1: all cores).
        keep_distances: keep the distance arrays (for visualisations).

    The thinning result (and so every number) depends on ``order`` only; ``seed=s`` is
    the order ``numpy.random.default_rng(s).permutation(N)``.
    """
    start = time.perf_counter()
    pred = _points(pred, "pred")
    gt = _points(gt, "gt")
    # every array below is kept in Morton order (coherent KD-trees, several times faster);
    # the indices into the inputs go along, so nothing depends on the order
    pred_order = morton_order(pred)
    if downsample:
        if order is None:
            order = thinning_order(len(pred), seed)
        kept = np.zeros(len(pred), dtype=bool)
        kept[thin_points(pred, downsample, order=order, spatial=pred_order)] = True
        keep = pred_order[kept[pred_order]]
    else:
        keep = pred_order
    down = pred[keep]
    if obs_mask is not None:
        bb = obs_mask.bb.astype(np.float32)  # the official casts BB to float32
        lo, hi = bb[0] - np.float32(patch), bb[1] + np.float32(2 * patch)
        inbound = _all_columns((down >= lo) & (down < hi))
        data_in = down[inbound]
        grid = np.around((data_in - bb[0]) / obs_mask.res).astype(np.int64)
        shape = np.array(obs_mask.mask.shape)
        in_grid = _all_columns((grid >= 0) & (grid < shape))
        g = grid[in_grid]
        in_obs = obs_mask.mask[g[:, 0], g[:, 1], g[:, 2]].astype(bool)
        data_in_obs = data_in[in_grid][in_obs]
        pred_index = keep[inbound][in_grid][in_obs]
    else:
        inbound = np.ones(len(down), dtype=bool)
        data_in = data_in_obs = down
        pred_index = keep
    gt_order = morton_order(gt)
    gt_sorted = gt[gt_order]
    if plane is not None:
        p = np.asarray(plane, dtype=np.float64).reshape(4)
        g = gt_sorted
        side = ((p[0] * g[:, 0] + p[1] * g[:, 1]) + p[2] * g[:, 2]) + p[3]
        gt_index = gt_order[side > 0]
        above = gt_sorted[side > 0]
    else:
        gt_index = gt_order
        above = gt_sorted
    d2s = _nearest(gt_sorted, data_in_obs, max_dist, workers)
    s2d = _nearest(data_in, above, max_dist, workers)
    # the means are taken in the official order (thinned points in visiting order, ground
    # truth in file order), so that they match its float sums to the last bit
    rank = np.empty(len(pred), dtype=np.int64)
    rank[order if downsample else np.arange(len(pred))] = np.arange(len(pred))
    acc, n_acc = _mean_below(_in_order(d2s, rank[pred_index], len(pred)), max_dist)
    comp, n_comp = _mean_below(_in_order(s2d, gt_index, len(gt)), max_dist)
    counts = {
        "pred": len(pred),
        "thinned": len(down),
        "inbound": int(inbound.sum()),
        "in_mask": len(data_in_obs),
        "acc_used": n_acc,
        "gt": len(gt),
        "gt_above": len(above),
        "comp_used": n_comp,
    }
    return DTUResult(
        accuracy=acc,
        completeness=comp,
        overall=(acc + comp) / 2,
        counts=counts,
        seconds=time.perf_counter() - start,
        d2s=d2s if keep_distances else None,
        s2d=s2d if keep_distances else None,
        pred_index=pred_index if keep_distances else None,
        gt_index=gt_index if keep_distances else None,
        thinned=np.sort(keep) if keep_distances else None,
    )


def _points(a: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name}: expected points of shape (N, 3), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: {int((~np.isfinite(arr)).any(1).sum())} points are not finite")
    return arr


@dataclass(frozen=True)
class DTUScanFiles:
    """The ground-truth files of one DTU scan (SampleSet/MVS Data layout)."""

    gt: Path
    obs_mask: Path | None
    plane: Path | None

    @classmethod
    def find(cls, root: str | os.PathLike[str], scan: int) -> DTUScanFiles:
        """``root/Points/stl/stl%03d_total.ply``, ``root/ObsMask/ObsMask<scan>_10.mat`` and
        ``root/ObsMask/Plane<scan>.mat`` (the masks are optional)."""
        root = Path(root)
        gt = root / "Points" / "stl" / f"stl{scan:03d}_total.ply"
        if not gt.is_file():
            raise MissingFileError(gt, f"ground truth of scan {scan} not found")
        obs = root / "ObsMask" / f"ObsMask{scan}_10.mat"
        plane = root / "ObsMask" / f"Plane{scan}.mat"
        return cls(gt, obs if obs.is_file() else None, plane if plane.is_file() else None)


def visualize(
    result: DTUResult,
    pred: np.ndarray,
    gt: np.ndarray,
    folder: str | os.PathLike[str],
    name: str,
    threshold: float = 10.0,
    max_dist: float = 20.0,
) -> tuple[Path, Path]:
    """Writes ``vis_<name>_d2s.ply`` (the thinned prediction) and ``vis_<name>_s2d.ply``
    (the ground truth), coloured by distance: white at 0 to red at ``threshold`` and
    beyond, green from ``max_dist`` on (dropped), blue where not scored (outside the mask,
    below the plane). Needs a result computed with ``keep_distances=True``."""
    r = result
    if r.d2s is None or r.s2d is None or r.thinned is None or r.pred_index is None:
        raise ValueError("visualize needs a result computed with keep_distances=True")
    assert r.gt_index is not None

    def colour(n: int, index: np.ndarray, d: np.ndarray) -> np.ndarray:
        rgb = np.tile(np.array([[0.0, 0.0, 1.0]]), (n, 1))
        t = np.clip(d / threshold, 0, 1)[:, None]
        scored = np.array([1.0, 0.0, 0.0]) * t + np.array([1.0, 1.0, 1.0]) * (1 - t)
        scored[d >= max_dist] = (0.0, 1.0, 0.0)
        rgb[index] = scored
        return (rgb * 255).round().astype(np.uint8)

    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    position = np.full(len(pred), -1, dtype=np.int64)
    position[r.thinned] = np.arange(len(r.thinned))
    folder = Path(folder)
    a = write_ply(
        folder / f"vis_{name}_d2s.ply",
        pred[r.thinned],
        colour(len(r.thinned), position[r.pred_index], r.d2s),
    )
    b = write_ply(folder / f"vis_{name}_s2d.ply", gt, colour(len(gt), r.gt_index, r.s2d))
    return a, b
