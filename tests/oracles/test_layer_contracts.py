"""Convolution blocks: defaults, refusals and the shapes the fast paths must not change.

``PlaneConv3d`` on the plane-major layout is compared with ``torch.nn.functional.conv3d``
on the volume for the kernels its fast paths special-case (one output channel, one input
channel, 1x1 with a stride, two planes, unequal strides and paddings per axis).
"""

from __future__ import annotations

import re

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from mvskit.nn import (
    ConvBnReLU2d,
    PlaneConv3d,
    PlaneConvBnReLU3d,
    cat_channels,
    fold_batchnorm,
    from_plane_major,
    layers,
    to_plane_major,
)

F64 = torch.float64


@pytest.mark.parametrize(
    ("cin", "cout", "kernel", "stride", "padding", "depth"),
    [
        (3, 1, (1, 1, 1), (1, 1, 1), (0, 0, 0), 3),  # one output: the matmul path
        (3, 1, (1, 3, 3), (1, 1, 1), (0, 1, 1), 3),  # one output, not pointwise
        (3, 1, (1, 1, 1), (1, 2, 2), (0, 0, 0), 3),  # one output, strided
        (1, 2, (1, 1, 1), (1, 1, 1), (0, 0, 0), 3),  # one input channel
        (3, 2, (1, 1, 1), (1, 1, 1), (0, 0, 0), 3),  # pointwise, two outputs
        (2, 3, (3, 3, 3), (1, 1, 1), (1, 1, 1), 2),  # depth taps with two planes
        (2, 3, (1, 3, 3), (1, 1, 2), (0, 1, 0), 3),  # unequal strides and paddings
        (2, 3, (3, 3, 3), (1, 2, 1), (1, 0, 1), 4),
    ],
)
def test_plane_conv_equals_conv3d_on_its_special_cases(
    cin: int, cout: int, kernel, stride, padding, depth: int
) -> None:
    torch.manual_seed(0)
    conv = PlaneConv3d(cin, cout, kernel, stride, padding, bias=True).double()
    x = torch.randn(2, cin, depth, 6, 7, dtype=F64, generator=torch.Generator().manual_seed(1))
    want = F.conv3d(x, conv.weight, conv.bias, stride, padding)
    got = from_plane_major(conv(to_plane_major(x), depth), depth)
    assert got.shape == want.shape
    torch.testing.assert_close(got, want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("depth", [2, 3, 5])
@pytest.mark.parametrize("channels_last", [False, True])
@pytest.mark.parametrize("stride", [(1, 1, 1), (1, 2, 1)])
@pytest.mark.parametrize("views", [True, False])
def test_plane_conv_depth_taps_have_conv3ds_gradients(
    monkeypatch, depth: int, channels_last: bool, stride, views: bool
) -> None:
    """The depth-3 path under autograd against ``F.conv3d``: the values and the gradients
    of the input, the weight and the bias, for three batch items (each item's planes
    apart). With ``DEPTH_TAP_VIEWS`` its own backward (each tap's convolution backward on
    views of the planes); without, autograd through copies of the planes."""
    monkeypatch.setattr(layers, "DEPTH_TAP_VIEWS", views)
    monkeypatch.setattr(layers, "TAP_VIEW_ELEMENTS", 0)  # the views even for small planes
    gen = torch.Generator().manual_seed(depth)
    conv = PlaneConv3d(2, 3, 3, stride, 1, bias=True).double()
    with torch.no_grad():
        conv.weight.copy_(torch.randn(conv.weight.shape, dtype=F64, generator=gen))
        conv.bias.copy_(torch.randn(3, dtype=F64, generator=gen))  # type: ignore[union-attr]
    x = torch.randn(3, 2, depth, 6, 7, dtype=F64, generator=gen)
    want_x = x.clone().requires_grad_()
    want = F.conv3d(want_x, conv.weight, conv.bias, stride, 1)
    g = torch.randn(want.shape, dtype=F64, generator=gen)
    want_grads = torch.autograd.grad(want, (want_x, conv.weight, conv.bias), g)
    planes = to_plane_major(x)
    if not channels_last:
        planes = planes.contiguous()
    planes.requires_grad_()
    got = from_plane_major(conv(planes, depth), depth)
    got_grads = torch.autograd.grad(got, (planes, conv.weight, conv.bias), g)
    torch.testing.assert_close(got, want, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(from_plane_major(got_grads[0], depth), want_grads[0])
    torch.testing.assert_close(got_grads[1], want_grads[1])
    torch.testing.assert_close(got_grads[2], want_grads[2])
    small = PlaneConv3d(1, 2, 3, 1, 1, bias=True).double()
    inputs = torch.randn(2 * depth, 1, 3, 4, dtype=F64, generator=gen, requires_grad=True)
    assert torch.autograd.gradcheck(
        lambda t, w, b: small(t, depth, w, b), (inputs, small.weight, small.bias)
    )


def test_plane_conv_defaults_are_stride_one_and_no_padding() -> None:
    conv = PlaneConv3d(2, 3, 1)
    assert conv.stride == (1, 1, 1) and conv.padding == (0, 0, 0) and conv.bias is None
    block = PlaneConvBnReLU3d(2, 3)
    assert block.conv.kernel_size == (3, 3, 3) and block.conv.padding == (1, 1, 1)


@pytest.mark.parametrize(
    ("kernel", "stride", "padding"),
    [
        ((1, 3, 3), (1, 1, 1), (1, 1, 1)),
        ((1, 3, 3), (2, 1, 1), (0, 1, 1)),
        ((3, 3, 3), (1, 1, 1), (0, 1, 1)),
        ((3, 3, 3), (2, 1, 1), (1, 1, 1)),
        ((2, 3, 3), (1, 1, 1), (1, 1, 1)),
        ((5, 3, 3), (1, 1, 1), (1, 1, 1)),
    ],
)
def test_unsupported_depth_kernels_are_refused_with_the_settings(kernel, stride, padding) -> None:
    message = (
        "PlaneConv3d supports depth kernels 1 (padding 0) and 3 (padding 1) with depth "
        f"stride 1, got kernel {kernel}, stride {stride}, padding {padding}"
    )
    with pytest.raises(ValueError, match="^" + re.escape(message) + "$"):
        PlaneConv3d(2, 3, kernel, stride, padding)


def test_conv_bn_relu_defaults_and_explicit_padding() -> None:
    assert ConvBnReLU2d(2, 3).conv.kernel_size == (3, 3)
    assert ConvBnReLU2d(2, 3).conv.padding == (1, 1)
    assert ConvBnReLU2d(2, 3, 5).conv.padding == (2, 2)  # kernel // 2
    assert ConvBnReLU2d(2, 3, 5, 2, 0).conv.padding == (0, 0)  # as given


def test_folding_batchnorm_into_a_conv_with_a_bias() -> None:
    gen = torch.Generator().manual_seed(2)
    bn = nn.BatchNorm2d(3).double().eval()
    assert bn.running_mean is not None and bn.running_var is not None
    with torch.no_grad():
        bn.running_mean.copy_(torch.randn(3, generator=gen, dtype=F64))
        bn.running_var.copy_(0.5 + torch.rand(3, generator=gen, dtype=F64))
        bn.weight.copy_(torch.randn(3, generator=gen, dtype=F64))
        bn.bias.copy_(torch.randn(3, generator=gen, dtype=F64))
    weight = torch.randn(3, 2, 3, 3, generator=gen, dtype=F64)
    bias = torch.randn(3, generator=gen, dtype=F64)
    x = torch.randn(2, 2, 5, 5, generator=gen, dtype=F64)
    w, b = fold_batchnorm(weight, bias, bn)
    want = bn(F.conv2d(x, weight, bias, padding=1))
    torch.testing.assert_close(F.conv2d(x, w, b, padding=1), want, rtol=1e-12, atol=1e-12)


def test_channel_concatenation_keeps_the_dtype_and_values() -> None:
    gen = torch.Generator().manual_seed(3)
    parts = [
        torch.randn(2, c, 4, 5, generator=gen, dtype=F64).contiguous(
            memory_format=torch.channels_last
        )
        for c in (2, 1, 3)
    ]
    out = cat_channels(parts)
    assert out.dtype == F64 and out.is_contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(out, torch.cat(parts, 1), rtol=0, atol=0)
    # a two-channel part in channels-last order is wide enough to keep that order
    two = [parts[0], torch.randn(2, 1, 4, 5, generator=gen, dtype=F64)]
    assert cat_channels(two).is_contiguous(memory_format=torch.channels_last)


@pytest.mark.parametrize("first", [torch.float32, F64])
def test_channel_concatenation_of_mixed_dtypes_promotes_like_torch_cat(
    first: torch.dtype,
) -> None:
    gen = torch.Generator().manual_seed(4)
    second = F64 if first == torch.float32 else torch.float32
    parts = [
        torch.randn(1, 2, 3, 4, generator=gen, dtype=dtype).contiguous(
            memory_format=torch.channels_last
        )
        for dtype in (first, second)
    ]
    out = cat_channels(parts)
    want = torch.cat(parts, 1)
    assert out.dtype == want.dtype == F64
    assert out.is_contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(out, want, rtol=0, atol=0)


@pytest.mark.parametrize("train", [False, True])
def test_deconv_bn_relu_defaults_are_k4_s2_p1_and_both_modes_match_the_formula(
    train: bool,
) -> None:
    from mvskit.nn import DeconvBnReLU2d

    gen = torch.Generator().manual_seed(4)
    block = DeconvBnReLU2d(3, 2).double()
    assert block.conv.kernel_size == (4, 4) and block.conv.stride == (2, 2)
    assert block.conv.padding == (1, 1) and block.conv.output_padding == (0, 0)
    assert block.conv.bias is None
    bn = block.bn
    assert bn.running_mean is not None and bn.running_var is not None
    with torch.no_grad():
        block.conv.weight.copy_(torch.randn(block.conv.weight.shape, generator=gen, dtype=F64))
        bn.running_mean.copy_(torch.randn(2, generator=gen, dtype=F64))
        bn.running_var.copy_(0.5 + torch.rand(2, generator=gen, dtype=F64))
        bn.weight.copy_(torch.randn(2, generator=gen, dtype=F64))
        bn.bias.copy_(torch.randn(2, generator=gen, dtype=F64))
    block.train(train)
    x = torch.randn(2, 3, 4, 5, generator=gen, dtype=F64)
    y = F.conv_transpose2d(x, block.conv.weight, None, 2, 1)
    mean, var = bn.running_mean.clone(), bn.running_var.clone()
    want = F.relu(F.batch_norm(y, mean, var, bn.weight, bn.bias, train, 0.0, bn.eps))
    got = block(x)
    assert got.shape == (2, 2, 8, 10)
    torch.testing.assert_close(got, want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("train", [False, True])
def test_deconv_bn_relu_with_an_output_padding_matches_the_formula(train: bool) -> None:
    from mvskit.nn import DeconvBnReLU2d

    gen = torch.Generator().manual_seed(5)
    block = DeconvBnReLU2d(2, 3, kernel_size=3, stride=2, padding=1, output_padding=1).double()
    assert block.conv.output_padding == (1, 1)
    bn = block.bn
    assert bn.running_mean is not None and bn.running_var is not None
    with torch.no_grad():
        block.conv.weight.copy_(torch.randn(block.conv.weight.shape, generator=gen, dtype=F64))
        bn.running_var.copy_(0.5 + torch.rand(3, generator=gen, dtype=F64))
        bn.bias.copy_(torch.randn(3, generator=gen, dtype=F64))
    block.train(train)
    x = torch.randn(1, 2, 3, 4, generator=gen, dtype=F64)
    y = F.conv_transpose2d(x, block.conv.weight, None, 2, 1, 1)
    mean, var = bn.running_mean.clone(), bn.running_var.clone()
    want = F.relu(F.batch_norm(y, mean, var, bn.weight, bn.bias, train, 0.0, bn.eps))
    got = block(x)
    assert got.shape == (1, 3, 6, 8)  # (h - 1) * 2 - 2 + 3 + 1
    torch.testing.assert_close(got, want, rtol=1e-12, atol=1e-12)


def test_a_one_output_unpadded_3x3_plane_conv_is_not_the_pointwise_path() -> None:
    torch.manual_seed(0)
    conv = PlaneConv3d(3, 1, (1, 3, 3), 1, 0).double()
    x = torch.randn(2, 3, 2, 6, 7, dtype=F64, generator=torch.Generator().manual_seed(1))
    want = F.conv3d(x, conv.weight, None)
    torch.testing.assert_close(from_plane_major(conv(to_plane_major(x), 2), 2), want)


def test_grouped_mean_refuses_unequal_groups_with_the_numbers() -> None:
    from mvskit.nn import grouped_mean

    with pytest.raises(ValueError, match=r"^6 channels cannot be split into 4 equal groups$"):
        grouped_mean(torch.zeros(1, 6, 2), 1, 4)


def test_plane_conv_takes_views_for_one_item_or_large_planes(monkeypatch) -> None:
    """With several batch items the outer taps convolve views only for planes of at least
    ``TAP_VIEW_ELEMENTS`` elements; one item's planes are always a view."""
    calls: list[bool] = []
    real = layers._DepthTaps.apply

    def spy(*args):  # type: ignore[no-untyped-def]
        calls.append(True)
        return real(*args)

    monkeypatch.setattr(layers._DepthTaps, "apply", spy)
    conv = PlaneConv3d(2, 2, 3, 1, 1)
    for items, limit, want in ((2, 10**9, False), (2, 2 * 4 * 5, True), (1, 10**9, True)):
        monkeypatch.setattr(layers, "TAP_VIEW_ELEMENTS", limit)
        calls.clear()
        x = torch.randn(items * 3, 2, 4, 5, requires_grad=True)
        conv(x, 3).sum().backward()
        assert bool(calls) == want, (items, limit)
