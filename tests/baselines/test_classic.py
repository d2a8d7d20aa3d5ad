"""The classic baseline: variance cost volume, 3D U-Net and smooth-L1 loss, checked
against closed forms (there is no official fixture for them)."""

from __future__ import annotations

import pytest
import torch
from mvskit_baselines.classic.smooth_l1 import SmoothL1DepthLoss
from mvskit_baselines.classic.unet3d import UNet3dNet
from mvskit_baselines.classic.variance import variance_volume

import mvskit
from tests.baselines.synthetic import plane_batch


def _views(B=2, S=3, C=4, D=5, H=3, W=4, seed=0):
    gen = torch.Generator().manual_seed(seed)
    ref = torch.randn(B, C, H, W, generator=gen, dtype=torch.float64)
    warped = torch.randn(B, S, C, D, H, W, generator=gen, dtype=torch.float64)
    return ref, warped


def test_variance_of_identical_views_is_zero() -> None:
    ref, _ = _views()
    warped = ref[:, None, :, None].expand(2, 3, 4, 5, 3, 4)
    torch.testing.assert_close(
        variance_volume(ref, warped),
        torch.zeros(2, 4, 5, 3, 4, dtype=torch.float64),
        rtol=0,
        atol=1e-15,
    )


def test_variance_is_the_population_variance_over_all_views() -> None:
    ref, warped = _views()
    stacked = torch.cat((ref[:, None, :, None].expand(-1, 1, -1, 5, -1, -1), warped), dim=1)
    expected = stacked.var(dim=1, unbiased=False)
    torch.testing.assert_close(variance_volume(ref, warped), expected, rtol=1e-12, atol=1e-12)
    # two views: ((a - b) / 2)^2
    two = variance_volume(ref, warped[:, :1])
    torch.testing.assert_close(two, ((ref[:, :, None] - warped[:, 0]) / 2) ** 2)


def test_variance_does_not_depend_on_the_source_order() -> None:
    ref, warped = _views(S=4)
    base = variance_volume(ref, warped)
    for order in ([3, 1, 0, 2], [1, 2, 3, 0]):
        torch.testing.assert_close(
            variance_volume(ref, warped[:, order]), base, rtol=1e-12, atol=1e-14
        )


def test_variance_is_invariant_to_a_common_offset_and_scales_quadratically() -> None:
    ref, warped = _views()
    base = variance_volume(ref, warped)
    torch.testing.assert_close(variance_volume(ref + 3.0, warped + 3.0), base)
    torch.testing.assert_close(variance_volume(2 * ref, 2 * warped), 4 * base)


def test_variance_rejects_mismatched_channels() -> None:
    ref, warped = _views()
    with pytest.raises(ValueError, match="warped"):
        variance_volume(ref[:, :3], warped)


@pytest.mark.parametrize("depth", [3, 4, 8, 12])
@pytest.mark.parametrize("downsample_depth", [True, False])
def test_unet3d_keeps_the_hypothesis_axis(depth: int, downsample_depth: bool) -> None:
    net = UNet3dNet(6, 2, downsample_depth).eval()
    with torch.no_grad():
        out = net(torch.randn(2, 6, depth, 16, 24))
    assert out.shape == (2, depth, 16, 24)


def test_unet3d_pads_depth_with_zero_planes_at_the_far_end() -> None:
    """With strides along D, a D that is no multiple of 8 runs as the volume padded with
    zero planes after its last plane, cropped back."""
    net = UNet3dNet(3, 2).eval()
    x = torch.randn(1, 3, 5, 8, 8)
    padded = torch.cat((x, torch.zeros(1, 3, 3, 8, 8)), dim=2)
    with torch.no_grad():
        torch.testing.assert_close(net(x), net(padded)[:, :5])


def test_smooth_l1_matches_the_closed_form() -> None:
    batch = plane_batch(batch_size=1)
    net = mvskit.build_network("casmvsnet_variance").eval()
    with torch.no_grad():
        out = net(batch)
    loss = SmoothL1DepthLoss(SmoothL1DepthLoss.Config(stage_weights=[1, 0, 0, 0]), 4)
    got = loss(out, batch)
    d = out.stages[0].depth
    gt = batch.depth[:, ::8, ::8]
    valid = batch.mask[:, ::8, ::8]
    err = (d - gt).abs()[valid]
    expected = torch.where(err < 1, 0.5 * err**2, err - 0.5).mean()
    torch.testing.assert_close(got.total, expected)
    assert set(got.terms) == {f"smooth_l1/stage{s}" for s in range(1, 5)}


def test_smooth_l1_refuses_a_winner_take_all_head_in_training() -> None:
    batch = plane_batch(batch_size=1)
    net = mvskit.build_network("casmvsnet_variance", ["model.head=wta"]).train()
    loss = SmoothL1DepthLoss(SmoothL1DepthLoss.Config(), 4)
    with pytest.raises(ValueError, match="soft_argmax"):
        loss(net(batch), batch)


def test_smooth_l1_checks_the_number_of_stage_weights() -> None:
    with pytest.raises(ValueError, match="3 values for a network with 4 stages"):
        SmoothL1DepthLoss(SmoothL1DepthLoss.Config(stage_weights=[1, 1, 1]), 4)
