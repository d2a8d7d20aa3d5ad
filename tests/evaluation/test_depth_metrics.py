"""Depth metrics: definitions on hand-made cases, aggregation, bad input."""

from __future__ import annotations

import math

import pytest
import torch

from mvskit.evaluation import DepthMetricsMeter, depth_metrics, depth_metrics_per_image


def test_hand_computed_values() -> None:
    gt = torch.full((1, 2, 3), 100.0)
    err = torch.tensor([[[0.5, 1.0, 2.5], [4.0, 9.0, -20.0]]])
    mask = torch.ones_like(gt, dtype=torch.bool)
    m = depth_metrics(gt + err, gt, mask)
    assert m["ade"] == pytest.approx((0.5 + 1 + 2.5 + 4 + 9 + 20) / 6)
    # strictly greater: an error of exactly 1 does not count for tde(1), 4 not for tde(4)
    assert m["tde_1"] == pytest.approx(100 * 4 / 6)
    assert m["tde_2"] == pytest.approx(100 * 4 / 6)
    assert m["tde_4"] == pytest.approx(100 * 2 / 6)
    assert m["tde_8"] == pytest.approx(100 * 2 / 6)
    assert m["tde_16"] == pytest.approx(100 * 1 / 6)
    assert m["images"] == 1


def test_mask_and_non_finite_ground_truth_are_excluded() -> None:
    gt = torch.tensor([[100.0, float("nan")], [100.0, 100.0]])
    pred = torch.tensor([[101.0, 0.0], [130.0, 100.0]])
    mask = torch.tensor([[1.0, 1.0], [0.2, 0.9]])  # float mask: > 0.5 is valid
    m = depth_metrics(pred, gt, mask, thresholds=(0.5,))
    assert m["ade"] == pytest.approx(0.5)
    assert m["tde_0.5"] == pytest.approx(50.0)


def test_mean_of_per_image_values_not_pooled() -> None:
    gt = torch.full((2, 2, 2), 10.0)
    pred = gt.clone()
    pred[0, 0, 0] += 8.0  # image 0: one error of 8 over 4 pixels
    mask = torch.ones_like(gt, dtype=torch.bool)
    mask[1] = False
    mask[1, 0, 0] = True  # image 1: one exact pixel
    m = depth_metrics(pred, gt, mask)
    assert m["ade"] == pytest.approx((8 / 4 + 0) / 2)  # pooled would be 8 / 5
    assert m["tde_4"] == pytest.approx((25.0 + 0.0) / 2)


def test_empty_images_are_skipped_and_all_empty_gives_nan() -> None:
    gt = torch.ones(2, 3, 3)
    mask = torch.zeros(2, 3, 3, dtype=torch.bool)
    mask[0, 1, 1] = True
    per = depth_metrics_per_image(gt + 3, gt, mask)
    assert per["valid"].tolist() == [1.0, 0.0]
    assert math.isnan(per["ade"][1].item())
    m = depth_metrics(gt + 3, gt, mask)
    assert m["ade"] == 3.0 and m["images"] == 1
    none = depth_metrics(gt, gt, torch.zeros_like(mask))
    assert math.isnan(none["ade"]) and none["images"] == 0


def test_meter_matches_one_big_batch() -> None:
    g = torch.Generator().manual_seed(0)
    gt = 500 + 100 * torch.rand(5, 6, 7, generator=g)
    pred = gt + 6 * torch.randn(5, 6, 7, generator=g)
    mask = torch.rand(5, 6, 7, generator=g) > 0.3
    meter = DepthMetricsMeter()
    meter.update(pred[:2], gt[:2], mask[:2])
    meter.update(pred[2:], gt[2:, None], mask[2:])  # (B, 1, H, W) is accepted too
    whole = depth_metrics(pred, gt, mask)
    for key, value in meter.compute().items():
        assert value == pytest.approx(whole[key]), key


def test_shape_mismatch_names_the_shapes() -> None:
    with pytest.raises(ValueError, match=r"\(2, 3\).*\(3, 2\)"):
        depth_metrics(torch.zeros(2, 3), torch.zeros(3, 2), torch.ones(2, 3, dtype=torch.bool))
    with pytest.raises(ValueError, match="thresholds"):
        depth_metrics(torch.zeros(2, 3), torch.zeros(2, 3), torch.ones(2, 3), thresholds=(-1,))
