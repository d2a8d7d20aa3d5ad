"""The classic baseline: variance cost volume, 3D U-Net and smooth-L1 loss, checked
against closed forms (there is no official fixture for them)."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from mvskit_baselines.classic.smooth_l1 import SmoothL1DepthLoss
from mvskit_baselines.classic.unet3d import UNet3dNet
from mvskit_baselines.classic.variance import variance_volume

import mvskit
from tests.baselines.synthetic import plane_batch

F64 = torch.float64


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


@pytest.mark.parametrize(
    ("ref_shape", "warped_shape", "message"),
    [
        ((2, 4, 3, 4, 1), (2, 3, 4, 5, 3, 4), "ref: expected shape (B, C, H, W) (4 dims)"),
        ((1, 4, 3, 4), (2, 3, 4, 5, 3, 4), "warped: expected shape (B, S, C, D, H, W) with B=1"),
        ((2, 3, 3, 4), (2, 3, 4, 5, 3, 4), "warped: expected shape (B, S, C, D, H, W) with C=3"),
        ((2, 4, 2, 4), (2, 3, 4, 5, 3, 4), "warped: expected shape (B, S, C, D, H, W) with H=2"),
        ((2, 4, 3, 3), (2, 3, 4, 5, 3, 4), "warped: expected shape (B, S, C, D, H, W) with W=3"),
        ((2, 4, 3, 4), (2, 3, 4, 5, 3), "warped: expected shape (B, S, C, D, H, W) (6 dims)"),
    ],
)
def test_variance_refusals_name_the_tensor_and_the_size(
    ref_shape: tuple[int, ...], warped_shape: tuple[int, ...], message: str
) -> None:
    """A reference of batch 1 would broadcast against any batch of sources: refused."""
    with pytest.raises(ValueError) as err:
        variance_volume(torch.zeros(ref_shape), torch.zeros(warped_shape))
    assert str(err.value).startswith(message)


def _randomise(net: torch.nn.Module, seed: int) -> None:
    """Random weights and BatchNorm statistics, so that no layer is close to an identity."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, torch.nn.modules.conv._ConvNd):
                m.weight.copy_(0.3 * torch.randn(m.weight.shape, generator=gen, dtype=F64))
            elif isinstance(m, torch.nn.BatchNorm3d):
                assert m.running_mean is not None and m.running_var is not None
                n = m.num_features
                m.running_mean.copy_(0.1 * torch.randn(n, generator=gen, dtype=F64))
                m.running_var.copy_(0.5 + torch.rand(n, generator=gen, dtype=F64))
                m.weight.copy_(1 + 0.2 * torch.randn(n, generator=gen, dtype=F64))
                m.bias.copy_(0.1 * torch.randn(n, generator=gen, dtype=F64))


def _bn_relu(y: torch.Tensor, bn: torch.nn.BatchNorm3d) -> torch.Tensor:
    assert bn.running_mean is not None and bn.running_var is not None
    out = F.batch_norm(y, bn.running_mean, bn.running_var, bn.weight, bn.bias, False, 0, bn.eps)
    return F.relu(out)


@pytest.mark.parametrize(("depth", "downsample_depth"), [(5, True), (8, True), (5, False)])
def test_unet3d_is_its_documented_formula(depth: int, downsample_depth: bool) -> None:
    """The module docstring's U-Net, written with functional ops: 3x3x3 convolutions with
    padding 1, strides (2 or 1, 2, 2) at conv1/3/5, transposed convolutions with output
    padding stride - 1, additive skips, zero planes after the last for a D that is no
    multiple of 8 when D is strided."""
    net = UNet3dNet(3, 2, downsample_depth).double().eval()
    _randomise(net, depth)
    down = (2 if downsample_depth else 1, 2, 2)
    x = torch.randn(1, 3, depth, 8, 16, generator=torch.Generator().manual_seed(9), dtype=F64)

    def conv(block, v, stride=(1, 1, 1)):
        return _bn_relu(F.conv3d(v, block.conv.weight, None, stride, 1), block.bn)

    def deconv(block, v):
        pad = tuple(s - 1 for s in down)
        return _bn_relu(F.conv_transpose3d(v, block.conv.weight, None, down, 1, pad), block.bn)

    v = F.pad(x, (0, 0, 0, 0, 0, (-depth) % 8)) if downsample_depth else x
    x0 = conv(net.conv0, v)
    x2 = conv(net.conv2, conv(net.conv1, x0, down))
    x4 = conv(net.conv4, conv(net.conv3, x2, down))
    y = conv(net.conv6, conv(net.conv5, x4, down))
    y = x0 + deconv(net.conv11, x2 + deconv(net.conv9, x4 + deconv(net.conv7, y)))
    want = F.conv3d(y, net.prob.weight, None, 1, 1)[:, 0, :depth]
    with torch.no_grad():
        got = net(x)
    torch.testing.assert_close(got, want, rtol=1e-10, atol=1e-12)


def test_unet3d_defaults_are_base_8_depth_strided_and_no_bias() -> None:
    net = UNet3dNet(3)
    assert net.conv0.conv.out_channels == 8 and net.conv1.conv.stride == (2, 2, 2)
    convs = [m for m in net.modules() if isinstance(m, torch.nn.modules.conv._ConvNd)]
    assert len(convs) == 11 and all(m.bias is None for m in convs)


@pytest.mark.parametrize("stride", [(1, 2, 1), (2, 1, 2), (1, 1, 2)])
def test_unet3d_transposed_block_inverts_each_stride(stride: tuple[int, int, int]) -> None:
    from mvskit_baselines.classic.unet3d import DeconvBnReLU3d

    block = DeconvBnReLU3d(2, 3, stride).eval()
    with torch.no_grad():
        out = block(torch.randn(1, 2, 3, 4, 5))
    assert out.shape == (1, 3, 3 * stride[0], 4 * stride[1], 5 * stride[2])


@pytest.mark.parametrize(("downsample_depth", "stride"), [(True, (2, 2, 2)), (False, (1, 2, 2))])
def test_unet3d_config_sets_the_depth_stride(
    downsample_depth: bool, stride: tuple[int, int, int]
) -> None:
    net = mvskit.build_network(
        "casmvsnet_variance",
        [f"model.regularizer.downsample_depth={str(downsample_depth).lower()}"],
    )
    for reg in net.regularizers:
        assert [b.conv.stride for b in (reg.net.conv1, reg.net.conv3, reg.net.conv5)] == [
            stride
        ] * 3
