"""GeoMVSNet building blocks checked against closed forms and independent computations."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
from mvskit_baselines.geomvsnet.aggregator import GeometryAwareAggregation
from mvskit_baselines.geomvsnet.blocks import closest_pool
from mvskit_baselines.geomvsnet.filter import frequency_filter
from mvskit_baselines.geomvsnet.fusion_net import GeometryFusion
from mvskit_baselines.geomvsnet.regularizer import GeoReg2d
from torch import Tensor

import mvskit
from mvskit.components import GroupCorrelation
from mvskit.kernel.records import StageContext, StageOutput
from tests.baselines.synthetic import plane_batch


def test_closest_pool_keeps_the_smallest_valid_value() -> None:
    d = torch.tensor([[0.5, 0.2, -0.1, -0.3], [0.4, 0.9, -0.2, -0.4]]).view(1, 1, 2, 4)
    valid = (d > 0).float()
    pooled, mask = closest_pool(d, valid)
    # window 1: valid {0.5, 0.2, 0.4, 0.9} -> 0.2; window 2: none valid -> min of all, -0.4
    # (the official +-600 encoding costs float32 digits in windows without a valid pixel)
    torch.testing.assert_close(pooled.flatten(), torch.tensor([0.2, -0.4]), rtol=0, atol=1e-4)
    torch.testing.assert_close(mask.flatten(), torch.tensor([1.0, 0.0]))
    # a window with one valid pixel keeps it even when invalid ones are smaller
    d2 = torch.tensor([[0.7, -0.5], [-0.9, -0.6]]).view(1, 1, 2, 2)
    pooled2, mask2 = closest_pool(d2, (d2 > 0).float())
    assert pooled2.item() == pytest.approx(0.7) and mask2.item() == 1.0


def _numpy_filter(depth: np.ndarray, rho: float) -> np.ndarray:
    h, w = depth.shape[-2:]
    spec = np.fft.fftshift(np.fft.fft2(depth), axes=(-2, -1))
    keep_rows = np.zeros(h, bool)
    keep_rows[int(h / 2 - h / rho / 2) : int(h / 2 + h / rho / 2)] = True
    keep_cols = np.zeros(w, bool)
    keep_cols[int(w / 2 - w / rho / 2) : int(w / 2 + w / rho / 2)] = True
    spec = spec * (keep_rows[:, None] & keep_cols[None, :])
    return np.abs(np.fft.ifft2(np.fft.ifftshift(spec, axes=(-2, -1))))


@pytest.mark.parametrize("size", [(16, 24), (32, 48), (17, 30), (64, 96)])
@pytest.mark.parametrize("rho", [1.0, 2.0, 4.0, 9.0])
def test_frequency_filter_matches_a_numpy_low_pass(size: tuple[int, int], rho: float) -> None:
    gen = torch.Generator().manual_seed(1)
    depth = 500 + 100 * torch.rand(2, *size, generator=gen, dtype=torch.float64)
    got = frequency_filter(depth, rho)
    np.testing.assert_allclose(got.numpy(), _numpy_filter(depth.numpy(), rho), rtol=1e-10)


def test_frequency_filter_with_rho_one_is_the_identity_on_positive_depth() -> None:
    depth = 400 + 500 * torch.rand(3, 32, 40)
    torch.testing.assert_close(frequency_filter(depth, 1.0), depth, rtol=1e-5, atol=0)


def test_frequency_filter_drops_the_dc_term_on_short_sides() -> None:
    """At h = 16 and rho = 9 only row 7 of the centred spectrum survives; the DC term is
    row 8, so a constant map filters to zero (GeoMVSNet at 128-pixel inputs)."""
    depth = torch.full((1, 16, 24), 600.0, dtype=torch.float64)
    assert frequency_filter(depth, 9.0).abs().max().item() < 1e-9
    # with enough rows the DC term is kept and a constant stays constant
    torch.testing.assert_close(
        frequency_filter(torch.full((1, 144, 200), 600.0), 9.0),
        torch.full((1, 144, 200), 600.0),
        rtol=1e-5,
        atol=0,
    )


def test_frequency_filter_rejects_rho_below_one() -> None:
    with pytest.raises(ValueError, match="rho >= 1"):
        frequency_filter(torch.ones(1, 8, 8), 0.5)


@pytest.fixture(scope="module")
def fusion() -> GeometryFusion:
    torch.manual_seed(0)
    return GeometryFusion().eval()


@pytest.mark.parametrize("tail, channels", [(0, 32), (1, 16), (2, 8)])
@pytest.mark.parametrize("size", [(16, 24), (20, 28)])
def test_fusion_tails_and_sizes(
    fusion: GeometryFusion, tail: int, channels: int, size: tuple[int, int]
) -> None:
    """Each tail returns its width at the stage size, non-negative (it ends in a ReLU);
    sizes that are no multiple of 8 are padded and cropped back."""
    gen = torch.Generator().manual_seed(tail)
    rgb = torch.rand(2, 3, *size, generator=gen)
    depth = 500 + 100 * torch.rand(2, 1, *size, generator=gen)
    feature = torch.randn(2, channels, *size, generator=gen)
    with torch.no_grad():
        out = fusion(rgb, depth, torch.tensor([[425.0, 932.0]] * 2), feature, tail)
    assert out.shape == (2, channels, *size)
    assert (out >= 0).all() and torch.isfinite(out).all()


def test_fusion_normalises_depth_by_each_sample_range(fusion: GeometryFusion) -> None:
    """Scaling a sample's depth and its range together leaves the fused feature unchanged
    (the fusion sees (z - near) / (far - near) only)."""
    gen = torch.Generator().manual_seed(3)
    rgb = torch.rand(1, 3, 16, 16, generator=gen, dtype=torch.float64)
    depth = 500 + 100 * torch.rand(1, 1, 16, 16, generator=gen, dtype=torch.float64)
    feature = torch.randn(1, 8, 16, 16, generator=gen, dtype=torch.float64)
    rng = torch.tensor([[425.0, 932.0]], dtype=torch.float64)
    net = fusion.double()
    with torch.no_grad():
        a = net(rgb, depth, rng, feature, 2)
        b = net(rgb, 2 * depth, 2 * rng, feature, 2)
    fusion.float()
    torch.testing.assert_close(a, b, rtol=1e-9, atol=1e-9)


def _stage_ctx(net: mvskit.CascadeMVSNet, stage: int, previous: StageOutput | None):
    batch = plane_batch(batch_size=1)
    with torch.no_grad():
        feats = net.extract_features(batch.images)
    return feats[stage], net.stage_context(stage, batch, previous)


def test_aggregator_without_fusion_is_the_group_correlation() -> None:
    net = mvskit.build_network("geomvsnet").eval()
    agg = net.aggregators[0]
    assert isinstance(agg, GeometryAwareAggregation) and not agg.fuses
    feats, ctx = _stage_ctx(net, 0, None)
    hyp = net.samplers[0](ctx)
    from mvskit.geometry import plane_sweep

    warped = plane_sweep(feats[:, 1:], ctx.proj_src_from_ref, hyp)
    plain = GroupCorrelation(GroupCorrelation.Config(groups=8), agg.spec)
    assert torch.equal(agg(feats[:, 0], warped, ctx).volume, plain(feats[:, 0], warped, ctx).volume)


def test_one_fusion_network_is_shared_by_the_stages() -> None:
    net = mvskit.build_network("geomvsnet")
    fusing = [a for a in net.aggregators if a.fuses]
    assert len(fusing) == 3
    # every fusing stage declares the same shared key; the network builds it once
    assert {tuple(a.shared_modules()) for a in fusing} == {("geo_fusion",)}
    assert list(net.shared) == ["geo_fusion"]
    assert [a.tail for a in fusing] == [0, 1, 2]
    keys = [k for k in net.state_dict() if "geo_fusion" in k]
    assert keys and all(k.startswith("shared.geo_fusion.") for k in keys)
    assert not any(k.startswith("aggregators.") for k in net.state_dict())


def test_regularizer_prior_pools_planes_pairwise() -> None:
    """D' = 2 D planes are max-pooled in pairs (0, 1), (2, 3), ...; D' = D is untouched."""
    net = mvskit.build_network("geomvsnet").eval()
    reg = net.regularizers[2]
    assert isinstance(reg, GeoReg2d) and reg.uses_prior
    prob = torch.softmax(torch.randn(1, 8, 16, 16), dim=1)
    prev = StageOutput(
        depth=torch.ones(1, 16, 16),
        confidence=prob.max(1).values,
        prob=prob,
        hypotheses=torch.ones(1, 8, 16, 16),
    )
    ctx = StageContext(
        index=2,
        stride=2,
        intrinsics=torch.eye(3).expand(1, 2, 3, 3),
        cam_from_world=torch.eye(4).expand(1, 2, 4, 4),
        depth_range=torch.tensor([[400.0, 900.0]]),
        images=torch.rand(1, 2, 3, 64, 64),
        size=(32, 32),
        previous=prev,
    )
    cost = torch.randn(1, 4, 4, 32, 32)
    up = reg.upsampled_prior(cost, ctx)
    expected = torch.nn.functional.interpolate(
        prob, size=(32, 32), mode="bilinear", align_corners=False
    )
    torch.testing.assert_close(up.squeeze(1), expected)
    pooled = reg.prior(cost, ctx).squeeze(1)
    torch.testing.assert_close(pooled, expected.view(1, 4, 2, 32, 32).amax(2))
    same = reg.prior(torch.randn(1, 4, 8, 32, 32), ctx).squeeze(1)
    torch.testing.assert_close(same, expected)


def test_regularizer_logits_are_non_negative() -> None:
    net = mvskit.build_network("geomvsnet").eval()
    batch = plane_batch(batch_size=1)
    captured: list[Tensor] = []
    hooks = [
        r.register_forward_hook(lambda _m, _i, o: captured.append(o)) for r in net.regularizers
    ]
    with torch.no_grad():
        net(batch)
    for h in hooks:
        h.remove()
    assert len(captured) == 4 and all((c >= 0).all() for c in captured)


def _previous(prob: Tensor, **extras: Tensor) -> StageOutput:
    B, _, h, w = prob.shape
    return StageOutput(
        depth=torch.ones(B, h, w),
        confidence=prob.max(1).values,
        prob=prob,
        hypotheses=torch.ones_like(prob),
        extras=dict(extras),
    )


def _context(index: int, stride: int, size: tuple[int, int], previous: StageOutput | None):
    return StageContext(
        index=index,
        stride=stride,
        intrinsics=torch.eye(3).expand(1, 2, 3, 3),
        cam_from_world=torch.eye(4).expand(1, 2, 4, 4),
        depth_range=torch.tensor([[400.0, 900.0]]),
        images=torch.rand(1, 2, 3, size[0] * stride, size[1] * stride),
        size=size,
        previous=previous,
    )


@pytest.mark.parametrize("size", [(4, 6), (8, 6)], ids=["height-equals-D", "height-equals-prev-D"])
def test_regularizer_prior_pools_whenever_the_plane_counts_differ(size: tuple[int, int]) -> None:
    """D' = 8 previous planes onto D = 4, on maps whose height equals D or D'."""
    reg = mvskit.build_network("geomvsnet").eval().regularizers[2]
    prob = torch.softmax(torch.randn(1, 8, size[0] // 2, size[1] // 2), dim=1)
    ctx = _context(2, 2, size, _previous(prob))
    cost = torch.randn(1, 4, 4, *size)
    expected = torch.nn.functional.interpolate(prob, size=size, mode="bilinear")
    pooled = reg.prior(cost, ctx)
    assert pooled.shape == (1, 1, 4, *size)
    torch.testing.assert_close(pooled.squeeze(1), expected.view(1, 4, 2, *size).amax(2))


def test_regularizer_prior_takes_the_cost_dtype() -> None:
    reg = mvskit.build_network("geomvsnet").eval().regularizers[1]
    prob = torch.softmax(torch.randn(1, 8, 4, 4), dim=1)  # float32, as the cascade keeps it
    ctx = _context(1, 4, (8, 8), _previous(prob))
    assert reg.prior(torch.randn(1, 8, 8, 8, 8, dtype=torch.float64), ctx).dtype == torch.float64


def test_default_fusion_tail_refusal_names_the_official_strides() -> None:
    from mvskit_baselines.geomvsnet.aggregator import _tail

    with pytest.raises(ValueError) as err:
        _tail(8)
    assert str(err.value) == (
        "no default fusion_tail for stride 8 (the official network fuses at strides "
        "[4, 2, 1]); set fusion_tail for this stage"
    )


def test_an_explicit_fusion_tail_is_used_and_its_width_checked() -> None:
    with pytest.raises(mvskit.network.AssemblyError) as err:
        mvskit.build_network("geomvsnet", ["model.aggregator.fusion_tail=[null, 1, null, null]"])
    assert (
        "model.aggregator (baselines.geo_aggregator, stage 2): fusion_tail 1 of the geometry "
        "fusion produces 16 channels, but model.feature gives 32 channels at this stage "
        "(stride 4); choose the tail with fusion_tail (tails give (32, 16, 8) channels), a "
        "feature extractor whose widths match (e.g. base_channels 8), or fusion: false here"
    ) in str(err.value)


def test_explicit_fusion_settings_override_the_stage_defaults() -> None:
    net = mvskit.build_network("geomvsnet", ["model.aggregator.fusion=[false, false, true, false]"])
    assert [a.fuses for a in net.aggregators] == [False, False, True, False]
    assert [a.shared_modules() for a in net.aggregators][::2] == [
        {},
        {"geo_fusion": GeometryFusion},
    ]
    assert net.aggregators[3].shared_modules() == {}


@pytest.mark.parametrize("previous", [None, "without-depth-filtered"])
def test_fusing_without_the_previous_filtered_depth_names_the_stage(previous) -> None:
    agg = mvskit.build_network("geomvsnet").aggregators[1]
    prev = None if previous is None else _previous(torch.full((1, 8, 4, 4), 0.125))
    with pytest.raises(ValueError) as err:
        agg.previous_depth(_context(1, 4, (8, 8), prev), (8, 8))
    assert str(err.value) == (
        "baselines.geo_aggregator (stage 2) fuses with the previous stage's "
        "extras['depth_filtered'], which the previous stage output lacks"
    )


def test_previous_depth_is_upsampled_without_aligned_corners() -> None:
    agg = mvskit.build_network("geomvsnet").aggregators[1]
    prob = torch.full((1, 8, 1, 2), 0.125)
    prev = _previous(prob, depth_filtered=torch.tensor([[[0.0, 1.0]]]))
    up = agg.previous_depth(_context(1, 4, (1, 4), prev), (1, 4))
    # pixel centres at 0.25, 0.75, 1.25, 1.75 source pixels (clamped at both ends)
    torch.testing.assert_close(up.flatten(), torch.tensor([0.0, 0.25, 0.75, 1.0]))


def test_fusion_on_non_square_maps_in_the_feature_dtype() -> None:
    """The image and the float32 previous depth enter the fusion in the feature's dtype;
    the previous depth is resized to the feature's height and width."""
    net = mvskit.build_network("geomvsnet").eval().double()
    agg = net.aggregators[1]
    prev = _previous(torch.full((1, 8, 4, 6), 0.125), depth_filtered=600 + torch.rand(1, 4, 6))
    ctx = replace(_context(1, 4, (8, 12), prev), shared=dict(net.shared))
    ref = torch.randn(1, 32, 8, 12, dtype=torch.float64)
    with torch.no_grad():
        fused = agg.fuse(ref, ctx)
    assert fused.shape == (1, 32, 8, 12) and fused.dtype == torch.float64


def test_unset_fusion_and_prior_follow_the_previous_stage() -> None:
    net = mvskit.build_network(
        "geomvsnet", ["model.aggregator.fusion=null", "model.regularizer.prior=null"]
    )
    assert [a.fuses for a in net.aggregators] == [False, True, True, True]
    assert [r.uses_prior for r in net.regularizers] == [False, True, True, True]


def test_an_explicit_prior_setting_is_used() -> None:
    net = mvskit.build_network("geomvsnet", ["model.regularizer.prior=[false, false, true, false]"])
    assert [r.uses_prior for r in net.regularizers] == [False, False, True, False]


def test_stages_that_do_not_fuse_accept_any_feature_width() -> None:
    """Fusion tails are checked against the feature widths only where a stage fuses."""
    net = mvskit.build_network(
        "geomvsnet", ["model.aggregator.fusion=false", "model.feature.base_channels=16"]
    )
    assert not any(a.fuses for a in net.aggregators)


def test_fusion_casts_a_wider_image_and_depth_to_the_feature_dtype() -> None:
    net = mvskit.build_network("geomvsnet").eval()
    agg = net.aggregators[2]
    depth = 600 + torch.rand(1, 8, 6, dtype=torch.float64)
    prev = _previous(torch.full((1, 8, 8, 6), 0.125), depth_filtered=depth)
    ctx = replace(_context(2, 2, (16, 12), prev), shared=dict(net.shared))
    ctx = replace(ctx, images=ctx.images.double())
    with torch.no_grad():
        fused = agg.fuse(torch.randn(1, 16, 16, 12), ctx)
    assert fused.shape == (1, 16, 16, 12) and fused.dtype == torch.float32
