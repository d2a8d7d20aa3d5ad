"""The DTU scores are the official float sums to the bit, and the fast KD-trees give the
same distances as SciPy's defaults."""

from __future__ import annotations

import numpy as np
from scipy.io import savemat
from scipy.spatial import cKDTree

from mvskit.evaluation.dtu import ObsMask, dtu_eval
from mvskit.evaluation.spatial import kd_tree
from mvskit.evaluation.thinning import thin_points, thinning_order


def _surface(n: int, rng: np.random.Generator) -> np.ndarray:
    xy = rng.random((n, 2)) * 40 - 20
    return np.c_[xy, 3 * np.sin(xy[:, 0] / 5) + rng.normal(scale=0.2, size=n)]


def test_scores_are_the_official_sums_in_its_order() -> None:
    rng = np.random.default_rng(5)
    gt, pred = _surface(40000, rng), _surface(30000, rng)
    pred[:900, 2] += rng.uniform(3, 30, 900)  # outliers, some beyond 20 mm
    order = thinning_order(len(pred), 3)
    r = dtu_eval(pred, gt, order=order, plane=np.array([0.0, 0.0, 1.0, 2.5]))
    # the official steps: thinned points in visiting order, ground truth in file order
    kept = np.zeros(len(pred), dtype=bool)
    kept[thin_points(pred, 0.2, order=order)] = True
    down = pred[order][kept[order]]
    above = gt[gt[:, 2] + 2.5 > 0]
    d2s, _ = cKDTree(gt).query(down, k=1)
    s2d, _ = cKDTree(down).query(above, k=1)
    assert r.accuracy == d2s[d2s < 20].mean()  # equal to the last bit, not approximately
    assert r.completeness == s2d[s2d < 20].mean()
    assert r.counts["acc_used"] == int((d2s < 20).sum())


def test_fast_trees_give_the_default_distances_and_pairs() -> None:
    rng = np.random.default_rng(2)
    pts, queries = _surface(4000, rng), _surface(3000, rng)
    queries[:100, 2] += 12.0
    want, _ = cKDTree(pts).query(queries, k=1)
    got, _ = kd_tree(pts).query(queries, k=1)
    assert np.array_equal(got, want)
    pairs = kd_tree(pts, pairs=True).query_pairs(0.3, output_type="ndarray")
    default = cKDTree(pts).query_pairs(0.3, output_type="ndarray")
    assert {tuple(p) for p in pairs} == {tuple(p) for p in default}


def test_a_logical_obs_mask_stays_uint8_and_selects_the_same_points(tmp_path) -> None:
    mask = np.zeros((10, 10, 10), dtype=bool)
    mask[5, 5, 5] = True
    bb = np.array([[-5.0, -5.0, -4.5], [5.0, 5.0, 5.0]])
    savemat(tmp_path / "ObsMask1_10.mat", {"ObsMask": mask, "BB": bb, "Res": 1.0})
    loaded = ObsMask.load(tmp_path / "ObsMask1_10.mat")
    assert loaded.mask.dtype == np.uint8  # hundreds of MB at DTU's size: not copied
    gt = np.array([[0.0, 0, 0], [0, 0, 5], [3, 0, 0]])
    pred = gt + np.array([0, 0, 0.5])
    a = dtu_eval(pred, gt, obs_mask=loaded, downsample=0)
    b = dtu_eval(pred, gt, obs_mask=ObsMask(mask, bb, 1.0), downsample=0)
    assert a.counts == b.counts and a.accuracy == b.accuracy == 0.5
