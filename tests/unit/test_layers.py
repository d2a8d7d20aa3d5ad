"""The plane-major convolution blocks equal the 3-D convolutions whose weights they hold."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from mvskit.nn import (
    PlaneConv3d,
    PlaneConvBnReLU3d,
    PlaneDeconvBnReLU3d,
    cat_channels,
    from_plane_major,
    to_plane_major,
)

B, C, D, H, W = 2, 4, 3, 6, 8


def _volume(seed: int = 0) -> torch.Tensor:
    return torch.randn(B, C, D, H, W, generator=torch.Generator().manual_seed(seed))


def _randomise_bn(bn: torch.nn.BatchNorm2d) -> None:
    gen = torch.Generator().manual_seed(1)
    n = bn.num_features
    bn.running_mean.copy_(torch.randn(n, generator=gen) * 0.1)
    bn.running_var.copy_(torch.rand(n, generator=gen) + 0.5)
    bn.weight.data.copy_(torch.rand(n, generator=gen) + 0.5)
    bn.bias.data.copy_(torch.randn(n, generator=gen) * 0.1)


@pytest.mark.parametrize(
    "out_channels, kernel, stride, padding",
    [
        (5, (1, 3, 3), 1, (0, 1, 1)),
        (5, (1, 3, 3), (1, 2, 2), (0, 1, 1)),
        (5, 3, 1, 1),
        (1, 1, 1, 0),  # one output channel: the channel-sum shortcut
        (1, 1, 1, (0, 1, 1)),  # ... which does not apply with spatial padding
    ],
)
@pytest.mark.parametrize("channels_last", [False, True])
def test_plane_conv_equals_conv3d(out_channels, kernel, stride, padding, channels_last) -> None:
    torch.manual_seed(0)
    conv = PlaneConv3d(C, out_channels, kernel, stride, padding, bias=True)
    x = _volume()
    expected = F.conv3d(x, conv.weight, conv.bias, conv.stride, conv.padding)
    planes = to_plane_major(x)
    if not channels_last:
        planes = planes.contiguous()
    got = from_plane_major(conv(planes, D), D)
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("train", [False, True])
def test_conv_bn_relu_folds_batchnorm_exactly(train: bool) -> None:
    torch.manual_seed(0)
    block = PlaneConvBnReLU3d(C, 5, 3, 1, 1)
    _randomise_bn(block.bn)
    block.train(train)
    x = _volume()
    bn = torch.nn.BatchNorm3d(5).train(train)
    bn.load_state_dict(block.bn.state_dict())
    expected = F.relu(bn(F.conv3d(x, block.conv.weight, None, 1, 1)))
    got = from_plane_major(block(to_plane_major(x), D), D)
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("train", [False, True])
def test_deconv_bn_relu_equals_conv_transpose3d(train: bool) -> None:
    torch.manual_seed(0)
    block = PlaneDeconvBnReLU3d(C, 5)
    _randomise_bn(block.bn)
    block.train(train)
    x = _volume()
    bn = torch.nn.BatchNorm3d(5).train(train)
    bn.load_state_dict(block.bn.state_dict())
    c = block.conv
    expected = F.relu(
        bn(F.conv_transpose3d(x, c.weight, None, c.stride, c.padding, c.output_padding))
    )
    got = from_plane_major(block(to_plane_major(x)), D)
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("batch", [1, 2])
def test_plane_major_layout_is_channels_last(batch: int) -> None:
    """Also for one volume, where the reshape alone would keep the volume's strides."""
    x = torch.randn(batch, C, D, H, W)
    planes = to_plane_major(x)
    assert planes.is_contiguous(memory_format=torch.channels_last)
    assert torch.equal(from_plane_major(planes, D), x)


def test_cat_channels_keeps_channels_last_with_one_channel_maps() -> None:
    wide = torch.randn(3, 5, 4, 6).contiguous(memory_format=torch.channels_last)
    geo = torch.randn(3, 1, 4, 6)
    for parts in ((wide, geo), (geo, wide), (geo, wide, geo)):
        got = cat_channels(parts)
        assert torch.equal(got, torch.cat(parts, dim=1))
        assert got.is_contiguous(memory_format=torch.channels_last)
    plain = torch.randn(3, 5, 4, 6)
    got = cat_channels((plain, geo))
    assert torch.equal(got, torch.cat((plain, geo), dim=1)) and got.is_contiguous()
    assert cat_channels((plain,)) is plain
