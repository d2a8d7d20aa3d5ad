"""Fusion parity: mvskit's fusers reproduce the official fused clouds of ``dypcd_case.npz``.

The fixture (``fusion_eval`` layout) holds one synthetic multi-view case and the clouds
the official scripts made from it: ICG-MVSNet's DTU dynamic fusion under OpenCV 5 and
OpenCV 4, its Tanks-and-Temples variant and GeoMVSNet's pcd fusion, with the parameters
they ran with (``params_*``). Sizes, views, pairs and parameters all come from the file.

Acceptance (the fixture README's): final-mask disagreement and point count within 0.05 %,
positions within 1e-3 mm on the pixels both keep, colours exact.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from mvskit.evaluation import depth_metrics_per_image
from mvskit.fusion import DynamicDTUFuser, DynamicTnTFuser, PcdFuser
from mvskit.kernel.interfaces.fuser import Fuser, FusionView
from tests.parity.conftest import fixture_case, fixture_dir

MASK_FRACTION = 5e-4
XYZ_TOL = 1e-3


@pytest.fixture(scope="module")
def case() -> dict[str, Any]:
    return fixture_case("fusion_eval", "dypcd_case.npz")


def _params(case: dict[str, Any], key: str) -> dict[str, Any]:
    return json.loads(str(case[key]))


def _views(case: dict[str, Any], with_stages: bool = False) -> list[FusionView]:
    t = torch.from_numpy
    return [
        FusionView(
            depth=t(case["depth_est"][v]),
            confidence=t(case["confidence"][v]),
            image=t(case["images"][v]),
            K=t(case["K"][v]),
            cam_from_world=t(case["E"][v]),
            sources=[int(s) for s in case["pair_src"][v]],
            stage_confidences=t(case["conf_stages"][v]) if with_stages else None,
        )
        for v in range(case["depth_est"].shape[0])
    ]


def _dynamic(p: dict[str, Any]) -> dict[str, Any]:
    """The dynamic-consistency settings both official dynamic fusions ran with."""
    return {
        "conf": p["conf"],
        "start_level": p["s"],
        "end_level": p["e"] - 1,
        "dist_base": p["dist_base"],
        "rel_diff_base": p["rel_diff_base"],
    }


def _dtu(case: dict[str, Any], remap: str) -> Fuser:
    p = _params(case, "params_dypcd")
    return DynamicDTUFuser(
        DynamicDTUFuser.Config(**_dynamic(p), keep_confident=p["conf_override"], remap=remap)
    )


def _tnt(case: dict[str, Any]) -> Fuser:
    p = _params(case, "params_tnt")
    assert p["rel_schedule"] == "i*rel_diff_base"
    assert "product" in p["confidence"]
    return DynamicTnTFuser(DynamicTnTFuser.Config(**_dynamic(p), confidence="stage_product"))


def _pcd(case: dict[str, Any]) -> Fuser:
    p = _params(case, "params_pcd")
    return PcdFuser(
        PcdFuser.Config(
            conf=p["conf"],
            min_views=p["thres_view"],
            pixel_error=p["dist_px"],
            relative_error=p["rel_depth"],
        )
    )


VARIANTS = {
    "dypcd": (lambda c: _dtu(c, "opencv5"), False),
    "dypcd_cv4": (lambda c: _dtu(c, "opencv4"), False),
    "tnt": (_tnt, True),
    "pcd": (_pcd, False),
}


def _compare(prefix: str, case: dict[str, Any], results: list) -> None:
    final = np.stack([r.final_mask.numpy() for r in results])
    ref_final = case[f"{prefix}_final_mask"]
    assert final.shape == ref_final.shape
    differ = int((final != ref_final).sum())
    assert differ <= MASK_FRACTION * ref_final.sum(), f"{differ} final-mask pixels differ"
    xyz = np.concatenate([r.points.xyz.numpy() for r in results])
    rgb = np.concatenate([r.points.rgb.numpy() for r in results])
    count = int(case[f"{prefix}_count"])
    assert len(case[f"{prefix}_xyz"]) == count
    assert abs(len(xyz) - count) <= MASK_FRACTION * count
    # the points of the pixels both keep, in both clouds' (view, row-major) order
    both = (final & ref_final).reshape(-1)
    mine = np.cumsum(final.reshape(-1))[both] - 1
    theirs = np.cumsum(ref_final.reshape(-1))[both] - 1
    err = np.abs(xyz[mine].astype(np.float64) - case[f"{prefix}_xyz"][theirs]).max()
    assert err <= XYZ_TOL, f"positions differ by up to {err} on shared pixels"
    assert np.array_equal(rgb[mine], case[f"{prefix}_rgb"][theirs])
    counts = case.get(f"{prefix}_view_counts")
    if counts is not None:
        mine_counts = np.array([len(r.points) for r in results])
        assert np.abs(mine_counts - counts).max() <= max(1, MASK_FRACTION * counts.max())


@pytest.mark.parametrize("prefix", list(VARIANTS))
def test_fused_cloud_matches_the_official(case: dict[str, Any], prefix: str) -> None:
    if f"{prefix}_final_mask" not in case:
        pytest.skip(f"fixture has no {prefix} result")
    make, with_stages = VARIANTS[prefix]
    fuser = make(case)
    results = list(fuser.iter_fuse(_views(case, with_stages)))
    _compare(prefix, case, results)
    if prefix == "dypcd":  # the geometric mask everywhere, as the official saves it
        fuser.config = fuser.config.model_copy(update={"full_masks": True})
        full = list(fuser.iter_fuse(_views(case, with_stages)))
        _compare(prefix, case, full)
        for key in ("photo", "geo"):
            mine = np.stack([getattr(r, f"{key}_mask").numpy() for r in full])
            ref = case[f"dypcd_{key}_mask"]
            assert int((mine != ref).sum()) <= MASK_FRACTION * ref.sum(), key


def test_depth_metrics_match_the_official(case: dict[str, Any]) -> None:
    pred, gt = torch.from_numpy(case["depth_est"]), torch.from_numpy(case["depth_gt"])
    mask = torch.from_numpy(case["gt_mask"])
    per = depth_metrics_per_image(pred, gt, mask, thresholds=(2, 4, 8))
    mine = torch.stack([per["ade"], per["tde_2"] / 100, per["tde_4"] / 100, per["tde_8"] / 100], 1)
    ref = torch.from_numpy(case["depth_metrics_per_view"])
    assert torch.allclose(mine, ref, rtol=1e-5, atol=1e-7)
    assert torch.allclose(mine.mean(0), torch.from_numpy(case["depth_metrics_mean"]), rtol=1e-5)


def test_fixture_is_what_the_readme_says(case: dict[str, Any]) -> None:
    """Internal consistency of the fixture (guards against a truncated download)."""
    V, H, W = case["depth_est"].shape
    assert case["images"].shape == (V, H, W, 3)
    assert case["pair_src"].shape[0] == V
    colours = np.concatenate([case["images"][v][case["dypcd_final_mask"][v]] for v in range(V)])
    assert np.array_equal(colours, case["dypcd_rgb"])
    assert Path(fixture_dir("fusion_eval")).is_dir()
