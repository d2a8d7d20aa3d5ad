"""Known answers of the plane-sweep helpers: normalisation, grids, zero depth, refusals.

Expected values are written out by hand; the inputs are non-square with every axis of a
different size, so a swapped or misplaced axis changes a number or a shape.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch

from mvskit.geometry import plane_sweep, sampling_grid, source_pixels
from mvskit.geometry.warping import channel_split, normalise_pixels
from mvskit.utils.shapes import ShapeError

F64 = torch.float64


def test_normalisation_maps_the_first_and_last_pixel_centres_to_minus_one_and_one() -> None:
    # width 5, height 3: u_n = u / 2 - 1, v_n = v / 1 - 1
    pixels = torch.tensor([[0.0, 0.0], [4.0, 2.0], [1.0, 1.5], [-1.0, 3.0]], dtype=F64)
    got = normalise_pixels(pixels, height=3, width=5)
    want = [[-1.0, -1.0], [1.0, 1.0], [-0.5, 0.5], [-1.5, 2.0]]
    assert got.tolist() == want


def _translation(tx: float, ty: float, B: int = 1, S: int = 1) -> torch.Tensor:
    """``proj_src_from_ref`` of a source shifted in the image plane: ``(x z + tx z, ...)``,
    realised as ``[[1, 0, 0, tx], ...]`` acting on ``(x z, y z, z, 1)`` at unit depth."""
    P = torch.eye(4, dtype=F64)
    P[0, 3], P[1, 3] = tx, ty
    return P.expand(B, S, 4, 4).clone()


def test_source_pixels_of_a_pure_image_shift_at_unit_depth() -> None:
    hyp = torch.ones(1, 2, 2, 3, dtype=F64)  # D = 2 planes at depth 1, 2 x 3 pixels
    pix = source_pixels(_translation(0.5, -2.0), hyp)
    assert pix.shape == (1, 1, 2, 6, 2)
    want = [[x + 0.5, y - 2.0] for y in range(2) for x in range(3)]
    assert pix[0, 0, 0].tolist() == want and pix[0, 0, 1].tolist() == want


def test_a_point_on_the_source_plane_is_divided_by_epsilon_not_zero() -> None:
    """Third component exactly 0 (the point is in the source camera's plane): 1e-9."""
    P = torch.eye(4, dtype=F64)
    P[2, 2], P[2, 3] = 0.0, 0.0  # z_src = 0 for every point
    hyp = torch.full((1, 1, 1, 2), 2.0, dtype=F64)
    pix = source_pixels(P.expand(1, 1, 4, 4), hyp)
    np.testing.assert_allclose(pix[0, 0, 0].numpy(), [[0.0, 0.0], [2.0 / 1e-9, 0.0]])


def test_sampling_grid_is_normalised_for_the_source_size() -> None:
    hyp = torch.ones(1, 1, 2, 3, dtype=F64)
    grid = sampling_grid(_translation(1.0, 1.0), hyp, (3, 5))  # source 3 x 5
    assert grid.shape == (1, 1, 1, 2, 3, 2)
    # reference pixel (x, y) samples source (x + 1, y + 1): u_n = (x + 1) / 2 - 1, v_n = y
    want = [[[(x + 1) / 2 - 1, float(y)] for x in range(3)] for y in range(2)]
    assert grid[0, 0, 0].tolist() == want


def test_plane_sweep_of_a_shift_reads_the_shifted_source_with_zeros_outside() -> None:
    src = torch.arange(15, dtype=F64).view(1, 1, 1, 3, 5)  # value 5 y + x
    hyp = torch.ones(1, 1, 3, 5, dtype=F64)
    out = plane_sweep(src, _translation(1.0, 0.0), hyp)
    assert out.shape == (1, 1, 1, 1, 3, 5)
    want = [[5 * y + x + 1 if x < 4 else 0.0 for x in range(5)] for y in range(3)]
    assert out[0, 0, 0, 0].tolist() == want
    # half a pixel down: the mean of two rows; the last row reads half outside
    half = plane_sweep(src, _translation(0.0, 0.5), hyp)[0, 0, 0, 0]
    want_half = [
        [5 * y + x + 2.5 if y < 2 else (5 * y + x) / 2 for x in range(5)] for y in range(3)
    ]
    np.testing.assert_allclose(half.numpy(), want_half, rtol=1e-12)


def test_plane_sweep_keeps_sources_channels_and_planes_apart() -> None:
    B, S, C, D, H, W = 2, 3, 2, 4, 3, 5
    gen = torch.Generator().manual_seed(0)
    src = torch.rand(B, S, C, H, W, generator=gen, dtype=F64)
    hyp = torch.ones(B, D, H, W, dtype=F64)
    out = plane_sweep(src, _translation(0.0, 0.0, B, S), hyp)  # the identity warp
    assert out.shape == (B, S, C, D, H, W)
    torch.testing.assert_close(out, src[:, :, :, None].expand_as(out), rtol=1e-12, atol=1e-14)


def test_plane_sweep_names_a_wrong_shape() -> None:
    src = torch.zeros(1, 2, 3, 4, 5, dtype=F64)
    hyp = torch.ones(1, 2, 4, 5, dtype=F64)
    P = _translation(0.0, 0.0, 1, 2)
    with pytest.raises(
        ShapeError, match=re.escape("proj_src_from_ref: expected shape (B, S, 4, 4) with S=2")
    ):
        plane_sweep(src, _translation(0.0, 0.0, 1, 3), hyp)
    with pytest.raises(
        ShapeError, match=re.escape("hypotheses: expected shape (B, D, H, W) with B=1")
    ):
        plane_sweep(src, P, torch.ones(2, 2, 4, 5, dtype=F64))
    with pytest.raises(
        ShapeError, match=re.escape("src_features: expected shape (B, S, C, Hs, Ws)")
    ):
        plane_sweep(src[0], P, hyp)
    with pytest.raises(
        ShapeError, match=re.escape("hypotheses: expected shape (B, D, H, W) with B=1")
    ):
        source_pixels(P, torch.ones(2, 2, 4, 5, dtype=F64))
    with pytest.raises(
        ShapeError, match=re.escape("proj_src_from_ref: expected shape (B, S, 4, 4)")
    ):
        source_pixels(P[:, :, :3], hyp)


@pytest.mark.parametrize("low", [torch.float16, torch.bfloat16])
def test_low_precision_features_are_warped_with_a_float32_grid(low: torch.dtype) -> None:
    """Half-precision features with float64 cameras and depths: everything is sampled at
    float32 (the grid of a 640-pixel map at float16 is off by pixels)."""
    gen = torch.Generator().manual_seed(1)
    src = torch.rand(1, 2, 3, 8, 640, generator=gen).to(low)
    P = _translation(0.37, 0.0, 1, 2)
    hyp = torch.ones(1, 2, 8, 640, dtype=F64)
    got = plane_sweep(src, P, hyp)
    assert got.dtype == torch.float32
    want = plane_sweep(src.float(), P.float(), hyp.float())
    assert torch.equal(got, want)
    # at float32 the grid hits x + 0.37 to within 1e-3 pixels even at x = 600
    x = torch.arange(640.0)
    grid = sampling_grid(P.float(), hyp.float(), (8, 640))[0, 0, 0, 0, :, 0]
    u = (grid + 1) * (640 - 1) / 2
    assert (u - (x + 0.37)).abs().max() < 1e-3


@pytest.mark.parametrize(
    ("items", "channels", "threads", "want"),
    [
        (1, 8, 1, 1),  # 8 channels: one item on one thread
        (1, 8, 2, 2),  # two items of 4 for two threads
        (1, 8, 8, 4),  # never below 2 channels an item
        (1, 64, 1, 8),  # groups of 8 channels
        (1, 16, 2, 2),
        (1, 16, 4, 4),
        (4, 8, 2, 1),  # enough items already
        (1, 12, 1, 1),  # 12 is not a multiple of 8
        (1, 12, 2, 2),
        (1, 3, 4, 1),  # odd channel counts are not split
    ],
)
def test_channel_split_counts(items: int, channels: int, threads: int, want: int) -> None:
    assert channel_split(items, channels, threads) == want


@pytest.mark.parametrize("threads", [1, 2, 4])
@pytest.mark.parametrize(("B", "C"), [(1, 8), (2, 8), (1, 16), (1, 6)])
def test_plane_sweep_in_channel_groups_is_the_whole_sampling(threads: int, B: int, C: int) -> None:
    """Without autograd the channels are sampled in groups; every value must be the one
    grid_sample gives for the whole map (the same arithmetic per sample: bit for bit)."""
    S, D, H, W = 2, 3, 6, 10
    gen = torch.Generator().manual_seed(1)
    src = torch.rand(B, S, C, H, W, generator=gen)
    hyp = 1.0 + torch.rand(B, D, H, W, generator=gen)
    P = torch.eye(4).expand(B, S, 4, 4).clone()
    P[..., 0, 3] = torch.rand(B, S, generator=gen) * 3 - 1.5  # shifts of a few pixels
    P[..., 1, 3] = torch.rand(B, S, generator=gen) * 2 - 1.0
    P[..., 0, 1] = 0.05  # and a shear, so rows sample differently
    old = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        with torch.no_grad():
            got = plane_sweep(src, P, hyp)
    finally:
        torch.set_num_threads(old)
    grid = sampling_grid(P, hyp, (H, W))
    want = torch.nn.functional.grid_sample(
        src.reshape(B * S, C, H, W),
        grid.reshape(B * S, D * H, W, 2),
        mode="bilinear",
        padding_mode="zeros",
        align_corners=True,
    ).reshape(B, S, C, D, H, W)
    assert got.shape == want.shape
    assert torch.equal(got, want)
