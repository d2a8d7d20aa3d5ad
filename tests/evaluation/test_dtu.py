"""DTU thinning and scores on hand-made clouds."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from mvskit.evaluation.dtu import ObsMask, dtu_eval
from mvskit.evaluation.thinning import thin_points


def _sequential(points: np.ndarray, radius: float, order: np.ndarray) -> np.ndarray:
    neighbours = cKDTree(points).query_ball_point(points, radius)
    keep = np.ones(len(points), dtype=bool)
    for i in order:
        if keep[i]:
            keep[neighbours[i]] = False
            keep[i] = True
    return np.flatnonzero(keep)


@given(st.integers(1, 400), st.floats(0.05, 0.6), st.integers(0, 2**31 - 1))
def test_thinning_equals_the_sequential_visit(n: int, radius: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    pts = rng.random((n, 3)) * np.array([3.0, 3.0, 0.3])
    order = rng.permutation(n)
    keep = thin_points(pts, radius, order=order)
    assert np.array_equal(keep, _sequential(pts, radius, order))
    if len(keep) > 1:
        d, _ = cKDTree(pts[keep]).query(pts[keep], k=2)
        assert d[:, 1].min() > radius


def test_thinning_checks_its_input() -> None:
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        thin_points(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="permutation"):
        thin_points(np.zeros((4, 3)), order=np.array([0, 0, 1, 2]))


def test_scores_by_hand() -> None:
    gt = np.array([[0.0, 0, 0], [10, 0, 0], [100, 0, 0]])
    pred = np.array([[0.0, 0, 1], [10, 0, 3], [50, 0, 0]])  # the last is 40 mm off: dropped
    r = dtu_eval(pred, gt, downsample=0)
    assert r.accuracy == pytest.approx(2.0)
    assert r.counts["acc_used"] == 2
    # gt (100, 0, 0) is 50 mm from the prediction: dropped from completeness
    assert r.completeness == pytest.approx((1 + 3) / 2)
    assert r.overall == pytest.approx((r.accuracy + r.completeness) / 2)


def test_plane_and_mask_select_points() -> None:
    gt = np.array([[0.0, 0, 0], [0, 0, 5], [3, 0, 0]])
    pred = gt + np.array([0, 0, 0.5])
    plane = np.array([0.0, 0.0, 1.0, -2.0])  # only gt with z > 2 counts
    r = dtu_eval(pred, gt, plane=plane, downsample=0)
    assert r.counts["gt_above"] == 1 and r.completeness == pytest.approx(0.5)
    mask = np.zeros((10, 10, 10), dtype=bool)
    mask[5, 5, 5] = True  # the voxel of (0, 0, 0.5) with BB_min = -5
    bb = np.array([[-5.0, -5.0, -4.5], [5.0, 5.0, 5.0]])
    r = dtu_eval(pred, gt, obs_mask=ObsMask(mask, bb, 1.0), downsample=0)
    assert r.counts["in_mask"] == 1 and r.accuracy == pytest.approx(0.5)
    assert r.counts["inbound"] == 3  # completeness still uses every inbound point


def test_bad_points_are_named() -> None:
    with pytest.raises(ValueError, match="pred"):
        dtu_eval(np.zeros((3, 2)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="not finite"):
        dtu_eval(np.array([[0.0, np.nan, 0.0]]), np.zeros((3, 3)))
