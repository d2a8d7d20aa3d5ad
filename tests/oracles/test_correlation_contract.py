"""Group correlation and view weighting: known answers, gradients and refusals.

The view weights are checked against numpy's softmax of the summed correlation divided by
the temperature; gradients against finite differences (``gradcheck``); bad shapes against
the exact message that names the tensor and the axis.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch

from mvskit.nn import group_correlation, softmax_view_weights, weighted_view_mean
from mvskit.utils.shapes import ShapeError

F64 = torch.float64


def _inputs(seed: int, B: int = 2, S: int = 3, C: int = 4, D: int = 3, H: int = 2, W: int = 3):
    gen = torch.Generator().manual_seed(seed)
    ref = torch.randn(B, C, H, W, generator=gen, dtype=F64)
    warped = torch.randn(B, S, C, D, H, W, generator=gen, dtype=F64)
    return ref, warped


@pytest.mark.parametrize("temperature", [0.5, 3.0])
def test_view_weights_are_a_softmax_of_the_summed_groups_over_the_temperature(
    temperature: float,
) -> None:
    gen = torch.Generator().manual_seed(0)
    cor = torch.randn(2, 3, 4, 5, 2, 3, generator=gen, dtype=F64)  # (B, S, G, D, H, W)
    got = softmax_view_weights(cor, temperature, channels=16)
    logits = cor.numpy().sum(2) / temperature
    e = np.exp(logits - logits.max(2, keepdims=True))
    want = e / e.sum(2, keepdims=True) / 4.0  # 1 / sqrt(16)
    np.testing.assert_allclose(got.numpy(), want, rtol=1e-12, atol=1e-15)


def _aggregate(ref: torch.Tensor, warped: torch.Tensor) -> torch.Tensor:
    cor = group_correlation(ref, warped, 2)
    return weighted_view_mean(cor, softmax_view_weights(cor, 1.5, ref.shape[1]))


def test_aggregation_gradients_match_finite_differences() -> None:
    ref, warped = _inputs(1, B=1, S=2, C=4, D=2, H=1, W=2)
    args = (ref.requires_grad_(True), warped.requires_grad_(True))
    assert torch.autograd.gradcheck(_aggregate, args)


@pytest.mark.parametrize("which", ["ref", "warped"])
def test_correlation_with_one_tracked_input(which: str) -> None:
    """Features of one side only carry a gradient (e.g. a frozen source branch)."""
    ref, warped = _inputs(2)
    with torch.no_grad():
        plain = group_correlation(ref, warped, 2)
    ref.requires_grad_(which == "ref")
    warped.requires_grad_(which == "warped")
    tracked = group_correlation(ref, warped, 2)
    assert tracked.requires_grad
    torch.testing.assert_close(tracked.detach(), plain, rtol=1e-12, atol=1e-14)
    tracked.sum().backward()
    grad = ref.grad if which == "ref" else warped.grad
    assert grad is not None and torch.isfinite(grad).all()


MISMATCHES = [
    # (ref shape, warped shape, message)
    ((2, 4, 2, 3), (3, 3, 4, 3, 2, 3), "warped: expected shape (B, S, C, D, H, W) with B=2"),
    ((2, 4, 2, 3), (2, 3, 6, 3, 2, 3), "warped: expected shape (B, S, C, D, H, W) with C=4"),
    ((2, 4, 2, 3), (2, 3, 4, 3, 5, 3), "warped: expected shape (B, S, C, D, H, W) with H=2"),
    ((2, 4, 2, 3), (2, 3, 4, 3, 2, 7), "warped: expected shape (B, S, C, D, H, W) with W=3"),
    ((2, 4, 2), (2, 3, 4, 3, 2, 3), "ref: expected shape (B, C, H, W) (4 dims)"),
]


@pytest.mark.parametrize(("ref_shape", "warped_shape", "message"), MISMATCHES)
@pytest.mark.parametrize("tracked", [False, True])
def test_mismatched_shapes_are_refused_naming_tensor_and_axis(
    ref_shape, warped_shape, message: str, tracked: bool
) -> None:
    ref = torch.zeros(ref_shape, dtype=F64, requires_grad=tracked)
    warped = torch.zeros(warped_shape, dtype=F64, requires_grad=tracked)
    with pytest.raises(ShapeError, match="^" + re.escape(message)):
        group_correlation(ref, warped, 2)


def test_groups_that_do_not_divide_the_channels_are_refused() -> None:
    ref, warped = _inputs(3, C=6)
    with pytest.raises(ValueError, match=r"^6 channels cannot be split into 4 equal groups$"):
        group_correlation(ref, warped, 4)
