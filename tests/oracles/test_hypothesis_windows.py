"""Refinement windows on non-square maps, shifted windows, and the refusals, by hand.

Expected planes are interpolated with numpy (bilinear, aligned corners) from values
written out here; each batch has samples with their own windows.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch

from mvskit.geometry.hypotheses import (
    inverse_bounds,
    inverse_refine,
    inverse_uniform,
    linear_refine,
)
from mvskit.testing.batches import assert_samples_independent

F64 = torch.float64


def _bilinear_aligned(planes: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``(..., h, w)`` -> ``(..., H, W)``: output ``(i, j)`` reads input
    ``(i (h-1)/(H-1), j (w-1)/(W-1))``, bilinearly."""
    h, w = planes.shape[-2:]
    H, W = size
    out = np.zeros((*planes.shape[:-2], H, W))
    for i in range(H):
        y = i * (h - 1) / (H - 1)
        y0 = min(int(np.floor(y)), h - 2)
        fy = y - y0
        for j in range(W):
            x = j * (w - 1) / (W - 1)
            x0 = min(int(np.floor(x)), w - 2)
            fx = x - x0
            out[..., i, j] = (
                planes[..., y0, x0] * (1 - fy) * (1 - fx)
                + planes[..., y0, x0 + 1] * (1 - fy) * fx
                + planes[..., y0 + 1, x0] * fy * (1 - fx)
                + planes[..., y0 + 1, x0 + 1] * fy * fx
            )
    return out


# per sample, a 2 x 3 map of winners (inverse depth) and one inverse spacing
CENTRE = np.array(
    [
        [[0.002, 0.0022, 0.0021], [0.0025, 0.003, 0.0024]],
        [[0.01, 0.012, 0.011], [0.009, 0.013, 0.01]],
    ]
)
SPACING = np.array([0.0002, 0.001])


def test_inverse_refinement_is_upsampled_on_a_non_square_map() -> None:
    inv_near = torch.from_numpy(CENTRE + SPACING[:, None, None])
    inv_far = torch.from_numpy(CENTRE - SPACING[:, None, None])
    hyp = assert_samples_independent(
        lambda a, b: inverse_refine(a, b, 3, (4, 7)), [inv_near, inv_far]
    )
    inv = np.stack([CENTRE + SPACING[:, None, None] * k for k in (-1, 0, 1)], 1)
    want = 1.0 / _bilinear_aligned(inv, (4, 7))
    assert hyp.shape == (2, 3, 4, 7)
    np.testing.assert_allclose(hyp.numpy(), want, rtol=1e-12)


def test_three_previous_planes_are_enough_for_inverse_bounds() -> None:
    planes = torch.tensor([1 / 0.001, 1 / 0.0015, 1 / 0.0025], dtype=F64)[None, :, None, None]
    depth = torch.full((1, 1, 1), 1 / 0.002, dtype=F64)
    near, far = inverse_bounds(depth, planes, 0.5)
    # 1/d* +- 0.5 (1/h[2] - 1/h[1]) = 0.002 +- 0.0005
    torch.testing.assert_close(near, torch.full_like(depth, 0.0025), rtol=1e-12, atol=0)
    torch.testing.assert_close(far, torch.full_like(depth, 0.0015), rtol=1e-12, atol=0)


def test_inverse_bounds_refuse_two_planes_naming_the_count() -> None:
    planes = torch.tensor([1000.0, 500.0], dtype=F64)[None, :, None, None]
    message = (
        "inverse-depth refinement reads planes 1 and 2 of the previous stage, which has "
        "only 2 hypotheses"
    )
    with pytest.raises(ValueError, match=re.escape(message)):
        inverse_bounds(torch.full((1, 1, 1), 700.0, dtype=F64), planes, 0.5)


def test_fewer_than_two_planes_are_refused_naming_the_count() -> None:
    one = torch.ones(2, dtype=F64)
    with pytest.raises(ValueError, match=r"^a depth sampler needs at least 2 hypotheses, got 1$"):
        inverse_uniform(one, 2 * one, 1, (2, 2))


def test_a_linear_window_below_the_floor_is_shifted_whole() -> None:
    """Window ``d* +- r |h1 - h0|`` moved up until its low end is the floor, its width kept;
    sample 1's window is above its floor and stays."""
    hyp = torch.tensor([[100.0, 200.0, 300.0], [1000.0, 1100.0, 1200.0]], dtype=F64)
    hyp = hyp[:, :, None, None].expand(2, 3, 1, 1).contiguous()
    depth = torch.tensor([120.0, 1100.0], dtype=F64)[:, None, None]
    floor = torch.tensor([150.0, 500.0], dtype=F64)[:, None, None]
    got = assert_samples_independent(
        lambda h, d, f: linear_refine(d, h, 1.0, 5, (1, 1), f), [hyp, depth, floor]
    )
    # sample 0: 120 +- 100 = [20, 220], shifted by 130 to [150, 350]; sample 1: [1000, 1200]
    want = torch.tensor(
        [[150.0, 200.0, 250.0, 300.0, 350.0], [1000.0, 1050.0, 1100.0, 1150.0, 1200.0]], dtype=F64
    )
    torch.testing.assert_close(got[:, :, 0, 0], want, rtol=1e-12, atol=0)


def test_linear_refinement_is_upsampled_with_aligned_corners_on_a_non_square_map() -> None:
    depth = 1.0 / CENTRE  # (2, 2, 3) winners
    spacing = np.array([20.0, 5.0])  # every window stays above the floor of 1
    planes = np.stack([np.arange(3) * s + 100.0 for s in spacing])  # h1 - h0 = spacing
    hyp = torch.from_numpy(planes[:, :, None, None].repeat(2, 2).repeat(3, 3))
    got = assert_samples_independent(
        lambda h, d: linear_refine(d, h, 2.0, 3, (3, 5), 1.0), [hyp, torch.from_numpy(depth)]
    )
    window = np.stack([depth + 2 * k * spacing[:, None, None] for k in (-1, 0, 1)], 1)
    np.testing.assert_allclose(got.numpy(), _bilinear_aligned(window, (3, 5)), rtol=1e-12)
