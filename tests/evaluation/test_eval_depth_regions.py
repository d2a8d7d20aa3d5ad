"""``mvskit eval depth`` breaks the metrics down by phenomenon region when the ground-truth
scan has masks."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from mvskit.cli import main
from mvskit.evaluation import depth_metrics_by_region
from mvskit.io import write_mask, write_pfm


def _scan(root: Path, rng: np.random.Generator, views: int = 3):
    gt = (500 + 80 * rng.random((views, 10, 12))).astype(np.float32)
    gt[:, 0, :4] = 0  # no surface there
    pred = (gt + rng.normal(scale=4.0, size=gt.shape)).astype(np.float32)
    masks = {
        "textureless": rng.random(gt.shape) > 0.6,
        "thin": rng.random(gt.shape) > 0.9,
    }
    masks["thin"][1] = False  # a view where the region is empty
    for v in range(views):
        write_pfm(root / "scan1" / "depths" / f"{v:08d}.pfm", gt[v])
        write_pfm(root / "pred" / f"{v:08d}.pfm", pred[v])
        for name, m in masks.items():
            write_mask(root / "scan1" / "masks" / name / f"{v:08d}.png", m[v])
    return gt, pred, masks


def test_regions_are_found_and_match_the_api(tmp_path: Path, capsys) -> None:
    gt, pred, masks = _scan(tmp_path, np.random.default_rng(1))
    out = tmp_path / "r.json"
    args = ["eval", "depth", str(tmp_path / "pred"), "--gt", str(tmp_path / "scan1" / "depths")]
    assert main([*args, "--json", str(out), "--thresholds", "2,8"]) == 0
    text = capsys.readouterr().out
    assert "by phenomenon region" in text and "textureless" in text
    got = json.loads(out.read_text())
    want = depth_metrics_by_region(
        torch.from_numpy(pred),
        torch.from_numpy(gt),
        torch.from_numpy(gt > 0),
        {k: torch.from_numpy(v) for k, v in masks.items()},
        thresholds=(2, 8),
    )
    assert list(got["regions"]) == ["all", "textureless", "thin"]
    for name, metrics in want.items():
        assert got["regions"][name] == pytest.approx(metrics), name
    assert got["regions"]["thin"]["images"] == 2
    assert got["regions"]["all"]["ade"] == pytest.approx(got["mean"]["ade"])
    row = got["images"][1]["regions"]
    assert row["thin"]["ade"] is None and row["thin"]["valid"] == 0  # NaN -> null in JSON
    # --no-regions, and an explicit --regions folder
    assert main([*args, "--no-regions", "--json", str(out)]) == 0
    assert "regions" not in json.loads(out.read_text())
    explicit = ["--regions", str(tmp_path / "scan1"), "--thresholds", "2,8", "--json", str(out)]
    assert main([*args, *explicit]) == 0
    assert json.loads(out.read_text())["regions"]["thin"] == pytest.approx(want["thin"])
    assert main([*args, "--regions", str(tmp_path / "pred")]) == 2
    assert "no masks/<phenomenon>/" in capsys.readouterr().err


def test_a_bad_mask_names_its_file(tmp_path: Path, capsys) -> None:
    _scan(tmp_path, np.random.default_rng(2), views=2)
    write_mask(tmp_path / "scan1" / "masks" / "thin" / "00000001.png", np.zeros((10, 11), bool))
    args = ["eval", "depth", str(tmp_path / "pred"), "--gt", str(tmp_path / "scan1" / "depths")]
    assert main(args) == 3
    err = capsys.readouterr().err
    assert "thin/00000001.png" in err and "10x11 (HxW)" in err
