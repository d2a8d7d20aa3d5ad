"""Tanks and Temples scores on a synthetic surface: transforms, crop, refinement, files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mvskit.evaluation import tnt


@pytest.fixture(scope="module")
def surface() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    xy = rng.random((20000, 2)) * 2 - 1
    gt = np.c_[xy, 0.1 * np.sin(3 * xy[:, 0]) * np.cos(2 * xy[:, 1])]
    half = gt[gt[:, 0] < 0]  # the reconstruction covers half of the surface
    recon = half + rng.normal(scale=0.002, size=half.shape)
    a = 0.05
    T = np.eye(4)
    T[:3, :3] = [[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]
    T[:3, 3] = [0.02, -0.01, 0.03]
    moved = (np.linalg.inv(T) @ np.c_[recon, np.ones(len(recon))].T).T[:, :3]
    return gt, moved, T


def test_known_transform_gives_high_scores(surface) -> None:
    gt, recon, T = surface
    good = tnt.tnt_eval(recon, gt, 0.01, transform=T)
    assert good.precision > 0.99 and 0.45 < good.recall < 0.6
    assert good.fscore == pytest.approx(
        2 * good.precision * good.recall / (good.precision + good.recall)
    )
    bad = tnt.tnt_eval(recon, gt, 0.01)
    assert bad.fscore < 0.2
    assert good.histogram["precision"][-1] == pytest.approx(1.0, abs=1e-3)


def test_refinement_recovers_an_offset(surface) -> None:
    gt, recon, T = surface
    off = T.copy()
    off[:3, 3] += 0.004
    coarse = tnt.tnt_eval(recon, gt, 0.01, transform=off)
    refined = tnt.tnt_eval(recon, gt, 0.01, transform=off, refine=True)
    assert refined.fscore > coarse.fscore
    assert np.abs(refined.transform[:3, 3] - T[:3, 3]).max() < 2e-3


def test_crop_and_files(surface, tmp_path: Path) -> None:
    gt, recon, T = surface
    crop = {
        "class_name": "SelectionPolygonVolume",
        "axis_max": 1.0,
        "axis_min": -1.0,
        "bounding_polygon": [[-0.5, -0.5, 0], [0.5, -0.5, 0], [0.5, 0.5, 0], [-0.5, 0.5, 0]],
        "orthogonal_axis": "Z",
        "version_major": 1,
        "version_minor": 0,
    }
    (tmp_path / "c.json").write_text(json.dumps(crop))
    r = tnt.tnt_eval(recon, gt, 0.01, transform=T, crop=tnt.load_crop(tmp_path / "c.json"))
    full = tnt.tnt_eval(recon, gt, 0.01, transform=T)
    assert r.counts["gt"] < full.counts["gt"] / 3
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(ValueError, match="SelectionPolygonVolume"):
        tnt.load_crop(tmp_path / "bad.json")
    np.savetxt(tmp_path / "T.txt", T)
    assert np.allclose(tnt.read_transform(tmp_path / "T.txt"), T)


def test_trajectory_alignment_recovers_a_similarity(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    poses = []
    for _ in range(30):
        p = np.eye(4)
        p[:3, 3] = rng.normal(size=3) * 2
        poses.append(p)
    S = np.eye(4)
    S[:3, :3] = 1.5 * np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]])
    S[:3, 3] = [1, 2, 3]
    reference = [np.linalg.inv(S) @ p for p in poses]  # reference frame differs by S^-1
    tnt.write_log(tmp_path / "traj.log", poses)
    back = tnt.read_log(tmp_path / "traj.log")
    assert all(np.allclose(a, b) for a, b in zip(back, poses))
    found = tnt.trajectory_alignment(back, reference, S)
    assert np.allclose(found, np.eye(4), atol=1e-6)
    with pytest.raises(ValueError, match="correspond by index"):
        tnt.trajectory_alignment(back[:-1], reference, S)
