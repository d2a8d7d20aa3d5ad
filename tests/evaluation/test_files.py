"""Matching depth maps, ground truth and masks by view number in folders."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mvskit.evaluation.files import depth_pairs
from mvskit.io import DataError, MissingFileError, write_mask, write_pfm


def _dtu_layout(root: Path, views: int = 3) -> None:
    """Predictions as ``mvskit infer`` names them, DTU's ``Depths_raw/<scan>`` with the
    ground-truth depth and the mask of every view in one folder."""
    rng = np.random.default_rng(0)
    for v in range(views):
        depth = (500 + 50 * rng.random((6, 8))).astype(np.float32)
        write_pfm(root / "pred" / f"{v:08d}.pfm", depth)
        write_pfm(root / "raw" / f"depth_map_{v:04d}.pfm", depth)
        write_mask(root / "raw" / f"depth_visual_{v:04d}.png", rng.random((6, 8)) > 0.5)


def test_masks_next_to_the_ground_truth_are_the_images(tmp_path: Path) -> None:
    _dtu_layout(tmp_path)
    pairs = depth_pairs(tmp_path / "pred", tmp_path / "raw", tmp_path / "raw")
    assert [v for v, *_ in pairs] == [0, 1, 2]
    assert [m.name for *_, m in pairs] == [f"depth_visual_{v:04d}.png" for v in range(3)]
    assert [g.name for _, _, g, _ in pairs] == [f"depth_map_{v:04d}.pfm" for v in range(3)]


def test_a_single_prediction_finds_its_mask_in_a_folder(tmp_path: Path) -> None:
    _dtu_layout(tmp_path)
    pred, gt = tmp_path / "pred" / "00000002.pfm", tmp_path / "raw" / "depth_map_0002.pfm"
    [(view, _, _, mask)] = depth_pairs(pred, gt, tmp_path / "raw")
    assert view == 2 and mask == tmp_path / "raw" / "depth_visual_0002.png"


def test_two_files_of_one_kind_for_a_view_are_refused(tmp_path: Path) -> None:
    _dtu_layout(tmp_path)
    write_mask(tmp_path / "raw" / "other_0001.png", np.ones((6, 8), dtype=bool))
    with pytest.raises(DataError, match="view 1 matches two files"):
        depth_pairs(tmp_path / "pred", tmp_path / "raw", tmp_path / "raw")


def test_a_missing_prediction_is_refused_unless_partial(tmp_path: Path) -> None:
    _dtu_layout(tmp_path, views=5)
    (tmp_path / "pred" / "00000003.pfm").unlink()
    with pytest.raises(MissingFileError, match=r"no prediction for 1 of the 5 .*views \[3\]"):
        depth_pairs(tmp_path / "pred", tmp_path / "raw", tmp_path / "raw")
    pairs = depth_pairs(tmp_path / "pred", tmp_path / "raw", tmp_path / "raw", partial=True)
    assert [v for v, *_ in pairs] == [0, 1, 2, 4]
