"""Pair selection and pose alignment of ``mvskit sfm`` (no pycolmap needed)."""

from __future__ import annotations

import numpy as np
import pytest

from mvskit.colmap.align import pose_errors, similarity_from_poses, umeyama
from mvskit.colmap.model import qvec_to_rotmat
from mvskit.colmap.pairs import (
    AUTO_EXHAUSTIVE_MAX,
    exhaustive_pairs,
    natural_key,
    pair_lines,
    resolve_matching,
    sequential_pairs,
)
from mvskit.colmap.sfm import ImageStats, SfmOptions, registration_advice


def test_exhaustive_pairs_are_every_pair_once() -> None:
    pairs = exhaustive_pairs(6)
    assert len(pairs) == 15 and len(set(pairs)) == 15
    assert all(i < j for i, j in pairs)


def test_sequential_pairs_are_the_neighbours_and_the_powers_of_two() -> None:
    pairs = set(sequential_pairs(40, overlap=3))
    # image 0: the next 3, and 2^0, 2^1, 2^2 places on (1, 2, 4)
    assert {j for i, j in pairs if i == 0} == {1, 2, 3, 4}
    assert {j for i, j in pairs if i == 37} == {38, 39}
    assert len(sequential_pairs(1000, overlap=10)) < 1000 * 10 * 2
    with pytest.raises(ValueError, match="overlap must be at least 1"):
        sequential_pairs(5, overlap=0)


def test_auto_matching_switches_at_the_stated_size() -> None:
    assert resolve_matching("auto", AUTO_EXHAUSTIVE_MAX) == "exhaustive"
    assert resolve_matching("auto", AUTO_EXHAUSTIVE_MAX + 1) == "sequential"
    assert resolve_matching("sequential", 3) == "sequential"
    with pytest.raises(ValueError, match="matching must be one of"):
        resolve_matching("vocabtree", 3)


def test_natural_order_and_match_list() -> None:
    names = sorted(["IMG_10.jpg", "IMG_2.jpg", "img_1.JPG"], key=natural_key)
    assert names == ["img_1.JPG", "IMG_2.jpg", "IMG_10.jpg"]
    assert pair_lines(names, [(0, 2)]) == "img_1.JPG IMG_10.jpg\n"


def _cameras(rng: np.random.Generator, n: int) -> np.ndarray:
    out = []
    for _ in range(n):
        E = np.eye(4)
        E[:3, :3] = qvec_to_rotmat(rng.normal(size=4))
        E[:3, 3] = rng.normal(scale=100.0, size=3)
        out.append(E)
    return np.stack(out)


def _move(E: np.ndarray, s: float, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The cameras in a frame with ``world_new = s R world + t`` (depths times ``s``)."""
    S = np.eye(4)
    S[:3, :3], S[:3, 3] = s * R, t
    moved = E @ np.linalg.inv(S)
    moved[:, :3, :] *= s
    return moved


@pytest.mark.parametrize("align", ["poses", "centers"])
def test_alignment_recovers_a_known_similarity(align: str) -> None:
    rng = np.random.default_rng(3)
    true = _cameras(rng, 6)
    R = qvec_to_rotmat(rng.normal(size=4))
    est = _move(true, 0.04, R, rng.normal(size=3))  # est = true seen in another frame
    errors = pose_errors(est, true, align=align)
    assert errors.scale == pytest.approx(25.0, rel=1e-9)
    assert errors.rotation_deg.max() < 1e-6 and errors.translation_rel.max() < 1e-9


def test_alignment_measures_a_known_perturbation() -> None:
    rng = np.random.default_rng(4)
    true = _cameras(rng, 5)
    est = true.copy()
    tilt = np.eye(4)
    tilt[:3, :3] = qvec_to_rotmat(np.array([np.cos(np.radians(1)), np.sin(np.radians(1)), 0, 0]))
    est[2] = tilt @ est[2]  # view 2 rotated by 2 degrees about its centre
    errors = pose_errors(est, true)
    # the common rotation is the mean of the five: it takes 1/5 of view 2's 2 degrees
    assert errors.rotation_deg[2] == pytest.approx(2.0 * 4 / 5, abs=0.02)
    assert np.delete(errors.rotation_deg, 2) == pytest.approx(np.full(4, 2.0 / 5), abs=0.02)


def test_centres_on_a_line_leave_umeyama_undetermined_but_not_the_pose_alignment() -> None:
    true = _cameras(np.random.default_rng(5), 4)
    true[:, :3, 3] = 0.0
    for k, E in enumerate(true):  # centres on the x axis
        E[:3, 3] = -E[:3, :3] @ np.array([10.0 * k, 0.0, 0.0])
    with pytest.raises(ValueError, match="on a line"):
        umeyama(np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]]), np.zeros((3, 3)))
    s, R, _ = similarity_from_poses(_move(true, 2.0, np.eye(3), np.ones(3)), true)
    assert s == pytest.approx(0.5) and np.allclose(R, np.eye(3))


def test_registration_advice_names_each_failure_and_its_remedy() -> None:
    stats = [
        ImageStats("a.jpg", 4000, 3, True),
        ImageStats("b.jpg", 3900, 2, True),
        ImageStats("dark.jpg", 120, 0, False),
        ImageStats("far.jpg", 2500, 0, False),
        ImageStats("odd.jpg", 2500, 1, False),
    ]
    text = registration_advice(stats, [2, 1], "sequential", SfmOptions())
    assert "dark.jpg (120 features, 0 verified pairs) has fewer than 500 SIFT features" in text
    assert "--peak-threshold" in text
    assert "far.jpg (2500 features, 0 verified pairs) shares no verified pair" in text
    assert "--matching exhaustive (now sequential)" in text
    assert (
        "odd.jpg (2500 features, 1 verified pairs) matched other images but could not be posed"
        in text
    )
    assert "--abs-pose-min-inliers 15 (now 30)" in text
    assert "2 separate models" in text and "--allow-partial" in text


def test_options_are_checked() -> None:
    with pytest.raises(ValueError, match="unknown camera model 'PINHOLEX'"):
        SfmOptions(camera_model="PINHOLEX")
    with pytest.raises(ValueError, match="camera_mode must be one of"):
        SfmOptions(camera_mode="per_folder")
    with pytest.raises(ValueError, match="init_min_tri_angle"):
        SfmOptions(init_min_tri_angle=0)
    with pytest.raises(ValueError, match="min_matches must be an integer, got 7.5"):
        SfmOptions(min_matches=7.5)  # type: ignore[arg-type]
    assert SfmOptions(abs_pose_min_inliers=15.0).abs_pose_min_inliers == 15  # type: ignore[arg-type]
