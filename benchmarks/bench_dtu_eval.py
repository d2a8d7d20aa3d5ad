"""DTU evaluation speed: mvskit's ``dtu_eval`` on about a million points, against a
straightforward implementation (per-point greedy loop over KD-tree ball queries,
single-threaded nearest neighbours) in the same run.

    .venv/bin/python benchmarks/bench_dtu_eval.py --points 1000000

The synthetic case matches the size of the specification's timing (959 169 predicted and
1 000 000 ground-truth points on a 200 x 200 mm surface, an all-true observation mask).
The script prints both times, their ratio and whether the results are identical; the
ratio is to the implementation run in the same process, never to a typed-in figure.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mvskit.evaluation.dtu import ObsMask, dtu_eval  # noqa: E402
from mvskit.evaluation.thinning import thinning_order  # noqa: E402


def surface(n: int, rng: np.random.Generator, jitter: float) -> np.ndarray:
    xy = rng.random((n, 2)) * 200 - 100
    z = 8 * np.sin(xy[:, 0] / 17) * np.cos(xy[:, 1] / 23) + rng.normal(scale=jitter, size=n)
    return np.c_[xy, z]


def straightforward(
    pred: np.ndarray,
    gt: np.ndarray,
    mask: ObsMask,
    plane: np.ndarray,
    order: np.ndarray,
    radius: float,
    max_dist: float,
    patch: float,
) -> tuple:
    """The protocol written plainly: ball queries, a Python loop, one-thread KD queries."""
    shuffled = pred[order]
    neighbours = cKDTree(shuffled).query_ball_point(shuffled, radius)
    keep = np.ones(len(shuffled), dtype=bool)
    for i, idx in enumerate(neighbours):
        if keep[i]:
            keep[idx] = False
            keep[i] = True
    down = shuffled[keep]
    bb = mask.bb.astype(np.float32)
    inbound = ((down >= bb[0] - patch) & (down < bb[1] + 2 * patch)).all(1)
    data_in = down[inbound]
    grid = np.around((data_in - bb[0]) / mask.res).astype(np.int64)
    ok = ((grid >= 0) & (grid < np.array(mask.mask.shape))).all(1)
    g = grid[ok]
    data_obs = data_in[ok][mask.mask[g[:, 0], g[:, 1], g[:, 2]]]
    d2s, _ = cKDTree(gt).query(data_obs, k=1)
    side = ((plane[0] * gt[:, 0] + plane[1] * gt[:, 1]) + plane[2] * gt[:, 2]) + plane[3]
    s2d, _ = cKDTree(data_in).query(gt[side > 0], k=1)
    acc = d2s[d2s < max_dist].mean()
    comp = s2d[s2d < max_dist].mean()
    return acc, comp, (acc + comp) / 2, int(keep.sum())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=1_000_000, help="ground-truth points")
    parser.add_argument("--pred-points", type=int, default=959_169)
    parser.add_argument("--workers", type=int, default=-1, help="KD-tree query threads")
    parser.add_argument("--skip-baseline", action="store_true")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    gt = surface(args.points, rng, 0.0)
    pred = surface(args.pred_points, rng, 0.25)
    lo, hi = np.minimum(gt.min(0), pred.min(0)) - 5, np.maximum(gt.max(0), pred.max(0)) + 5
    shape = tuple(int(v) for v in np.ceil(hi - lo) + 1)
    mask = ObsMask(np.ones(shape, dtype=bool), np.stack([lo, hi]), 1.0)
    plane = np.array([0.0, 0.0, 0.0, 1.0])
    order = thinning_order(len(pred), 0)
    print(f"prediction {len(pred)} points, ground truth {len(gt)} points (200 x 200 mm)")

    t0 = time.perf_counter()
    r = dtu_eval(pred, gt, obs_mask=mask, plane=plane, order=order, workers=args.workers)
    mine_s = time.perf_counter() - t0
    print(
        f"mvskit dtu_eval: {mine_s:.2f} s  (accuracy {r.accuracy:.6f}, completeness "
        f"{r.completeness:.6f}, overall {r.overall:.6f} mm, {r.counts['thinned']} thinned)"
    )
    if not args.skip_baseline:
        t0 = time.perf_counter()
        acc, comp, overall, kept = straightforward(pred, gt, mask, plane, order, 0.2, 20.0, 60.0)
        base_s = time.perf_counter() - t0
        print(
            f"straightforward implementation, same run: {base_s:.2f} s "
            f"(ratio {base_s / mine_s:.1f}x)"
        )
        same = (
            kept == r.counts["thinned"]
            and abs(acc - r.accuracy) < 1e-12
            and abs(comp - r.completeness) < 1e-12
        )
        print(f"results identical: {same} (|d overall| = {abs(overall - r.overall):.1e} mm)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
