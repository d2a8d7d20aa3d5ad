"""Depth metrics per phenomenon region, and reading the regions' mask files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from mvskit.evaluation import (
    PHENOMENA,
    depth_metrics,
    depth_metrics_by_region,
    read_phenomenon_masks,
)
from mvskit.io import DataError, MissingFileError, write_mask, write_pfm


def _hand(pred: np.ndarray, gt: np.ndarray, region: np.ndarray, xs=(1, 2, 4, 8, 16)) -> dict:
    """Per-image mean |error| and % above X, averaged over images with region pixels."""
    rows = []
    for p, g, r in zip(pred, gt, region, strict=True):
        e = np.abs(p.astype(np.float64) - g.astype(np.float64))[r]
        if e.size:
            rows.append([e.mean(), *[100.0 * (e > x).mean() for x in xs]])
    keys = ["ade", *[f"tde_{x}" for x in xs]]
    if not rows:
        return {**dict.fromkeys(keys, math.nan), "images": 0, "pixels": 0}
    mean = np.mean(rows, axis=0)
    return {**dict(zip(keys, mean, strict=True)), "images": len(rows), "pixels": int(region.sum())}


def test_public_names() -> None:
    assert PHENOMENA == ("textureless", "repetitive", "occlusion", "thin", "specular", "exposure")


def test_exact_prediction_has_zero_error_in_every_region() -> None:
    rng = np.random.default_rng(0)
    gt = (500 + 100 * rng.random((2, 6, 7))).astype(np.float32)
    valid = rng.random(gt.shape) > 0.2
    masks = {p: torch.from_numpy(rng.random(gt.shape) > 0.5) for p in PHENOMENA}
    out = depth_metrics_by_region(
        torch.from_numpy(gt), torch.from_numpy(gt), torch.from_numpy(valid), masks
    )
    assert list(out) == ["all", *PHENOMENA]
    for name, m in out.items():
        assert m["ade"] == 0.0 and all(m[f"tde_{x}"] == 0.0 for x in (1, 2, 4, 8, 16)), name
        region = valid & (masks[name].numpy() if name != "all" else True)
        assert m["pixels"] == int(region.sum()) > 0


def test_perturbed_prediction_matches_a_hand_computation() -> None:
    gt = np.array(
        [
            [[500.0, 510.0, 520.0], [530.0, 540.0, np.inf]],
            [[600.0, 600.0, 600.0], [600.0, 600.0, 600.0]],
        ],
        dtype=np.float32,
    )
    noise = np.array([[[0.5, -3.0, 9.0], [-20.0, 1.5, 0.0]], [[2.0, 0.0, -17.0], [4.5, 0.0, 1.0]]])
    pred = (np.where(np.isfinite(gt), gt, 0) + noise).astype(np.float32)
    valid = np.array([[[1, 1, 1], [1, 0, 1]], [[1, 1, 1], [1, 1, 0]]], dtype=bool)
    textureless = np.array([[[1, 0, 1], [1, 1, 1]], [[0, 0, 0], [0, 0, 0]]], dtype=bool)
    thin = np.array([[[0, 1, 0], [0, 0, 0]], [[1, 0, 1], [1, 0, 0]]], dtype=bool)
    empty = np.zeros_like(valid)
    out = depth_metrics_by_region(
        torch.from_numpy(pred),
        torch.from_numpy(gt),
        torch.from_numpy(valid),
        {"textureless": torch.from_numpy(textureless), "thin": thin, "empty": empty},
    )
    finite = valid & np.isfinite(gt)  # the inf pixel is never valid
    for name, region in (
        ("all", finite),
        ("textureless", finite & textureless),
        ("thin", finite & thin),
        ("empty", empty),
    ):
        want = _hand(pred, gt, region)
        got = out[name]
        assert set(got) == set(want), name
        for key, value in want.items():
            if isinstance(value, float) and math.isnan(value):
                assert math.isnan(got[key]), (name, key)
            else:
                assert got[key] == pytest.approx(value, abs=1e-9), (name, key)
    # textureless: image 0 only, pixels |0.5|, |9|, |-20| -> ade 29.5 / 3
    assert out["textureless"]["ade"] == pytest.approx(29.5 / 3)
    assert out["textureless"]["images"] == 1 and out["thin"]["images"] == 2
    # the "all" region is exactly depth_metrics
    plain = depth_metrics(torch.from_numpy(pred), torch.from_numpy(gt), torch.from_numpy(valid))
    assert {k: out["all"][k] for k in plain} == pytest.approx(plain)


def test_shapes_and_reserved_names_are_checked() -> None:
    gt = torch.full((1, 1, 4, 5), 500.0)
    ok = torch.ones_like(gt, dtype=torch.bool)
    out = depth_metrics_by_region(gt + 1, gt, ok, {"thin": ok[0, 0]}, thresholds=(0.5, 2))
    assert out["thin"]["tde_0.5"] == 100.0 and out["thin"]["tde_2"] == 0.0
    with pytest.raises(ValueError, match=r"masks\['thin'\]"):
        depth_metrics_by_region(gt, gt, ok, {"thin": torch.ones(4, 4, dtype=torch.bool)})
    with pytest.raises(ValueError, match="reserved"):
        depth_metrics_by_region(gt, gt, ok, {"all": ok})


def test_read_masks(tmp_path: Path) -> None:
    scan = tmp_path / "scan1"
    (scan / "depths").mkdir(parents=True)
    assert read_phenomenon_masks(scan, 0) == {}
    write_pfm(scan / "depths" / "00000003.pfm", np.ones((4, 6), np.float32))
    a = np.zeros((4, 6), bool)
    a[1, 2:5] = True
    write_mask(scan / "masks" / "thin" / "00000003.png", a)
    write_mask(scan / "masks" / "textureless" / "00000003.png", ~a)
    write_mask(scan / "masks" / "00000003.png", np.ones((4, 6), bool))  # the validity mask
    (scan / "masks" / "notes").mkdir()  # not a phenomenon: ignored
    got = read_phenomenon_masks(scan, 3)
    assert list(got) == ["textureless", "thin"]
    assert (
        got["thin"].dtype == bool and (got["thin"] == a).all() and (got["textureless"] == ~a).all()
    )
    with pytest.raises(MissingFileError, match=r"textureless.00000004\.png"):
        read_phenomenon_masks(scan, 4)


def test_read_masks_refuses_bad_files(tmp_path: Path) -> None:
    scan = tmp_path / "scan1"
    write_pfm(scan / "depths" / "00000000.pfm", np.ones((4, 6), np.float32))
    write_mask(scan / "masks" / "occlusion" / "00000000.png", np.zeros((4, 5), bool))
    with pytest.raises(DataError, match=r"occlusion.00000000\.png.*4x5 \(HxW\), expected 4x6"):
        read_phenomenon_masks(scan, 0)
    write_mask(scan / "masks" / "occlusion" / "00000000.png", np.zeros((4, 6), bool))
    (scan / "masks" / "specular").mkdir()
    (scan / "masks" / "specular" / "00000000.png").write_bytes(b"not a png")
    with pytest.raises(DataError, match=r"specular.00000000\.png"):
        read_phenomenon_masks(scan, 0)
    # without a depth map the masks of a view must agree with each other
    other = tmp_path / "scan2"
    write_mask(other / "masks" / "textureless" / "00000001.png", np.zeros((3, 3), bool))
    write_mask(other / "masks" / "thin" / "00000001.png", np.zeros((3, 4), bool))
    with pytest.raises(DataError, match=r"thin.00000001\.png"):
        read_phenomenon_masks(other, 1)
