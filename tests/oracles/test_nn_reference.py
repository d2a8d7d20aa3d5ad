"""The feature pyramid and reg2d against plain references written from their layer tables.

The references use only ``torch.nn.functional`` with the module's weights, and take every
kernel size, stride, padding and skip connection from the layer tables in the docstrings of
:mod:`mvskit.nn.fpn` and :mod:`mvskit.nn.reg2d` (not from the module's attributes), so a
changed layer, skip or resampling convention in the module fails. BatchNorm statistics and
affine parameters are random, so that folding, eval and train paths all matter.
"""

from __future__ import annotations

from typing import Any

import pytest
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from mvskit.nn import FPN4, Reg2d


def _randomise_batchnorm(module: nn.Module, seed: int) -> None:
    gen = torch.Generator().manual_seed(seed)
    for m in module.modules():
        if isinstance(m, nn.modules.batchnorm._BatchNorm):
            assert m.running_mean is not None and m.running_var is not None
            n = m.num_features
            with torch.no_grad():
                m.running_mean.copy_(0.2 * torch.randn(n, generator=gen, dtype=torch.float64))
                m.running_var.copy_(0.5 + torch.rand(n, generator=gen, dtype=torch.float64))
                m.weight.copy_(0.5 + torch.rand(n, generator=gen, dtype=torch.float64))
                m.bias.copy_(0.1 * torch.randn(n, generator=gen, dtype=torch.float64))


def _bn(x: Tensor, bn: Any, train: bool) -> Tensor:
    return F.batch_norm(x, bn.running_mean, bn.running_var, bn.weight, bn.bias, train, 0.0, bn.eps)


def _cbr(x: Tensor, block: Any, stride: int, padding: int, train: bool) -> Tensor:
    y = F.conv2d(x, block.conv.weight, None, stride, padding)
    return F.relu(_bn(y, block.bn, train))


def _fpn_reference(fpn: Any, x: Tensor, train: bool) -> list[Tensor]:
    """The pyramid of the table in :mod:`mvskit.nn.fpn` (k3 s1 p1, then k5 s2 p2 and two
    k3 per level; top-down with bilinear x2 ``align_corners=True`` and 1x1 inner convs)."""

    def level(x: Tensor, seq: nn.Sequential, first_stride: int) -> Tensor:
        if first_stride == 1:
            return _cbr(_cbr(x, seq[0], 1, 1, train), seq[1], 1, 1, train)
        y = _cbr(x, seq[0], 2, 2, train)
        return _cbr(_cbr(y, seq[1], 1, 1, train), seq[2], 1, 1, train)

    c0 = level(x, fpn.conv0, 1)
    c1 = level(c0, fpn.conv1, 2)
    c2 = level(c1, fpn.conv2, 2)
    c3 = level(c2, fpn.conv3, 2)
    outs = [F.conv2d(c3, fpn.out1.weight)]
    top = c3
    for inner, out, skip in (
        (fpn.inner1, fpn.out2, c2),
        (fpn.inner2, fpn.out3, c1),
        (fpn.inner3, fpn.out4, c0),
    ):
        top = F.interpolate(top, scale_factor=2.0, mode="bilinear", align_corners=True)
        top = top + F.conv2d(skip, inner.weight, inner.bias)
        outs.append(F.conv2d(top, out.weight, None, 1, 1))
    return outs


def _shapes(module: nn.Module) -> dict[str, tuple[int, ...]]:
    """Parameter shapes, BatchNorm's left out."""
    return {
        k: tuple(v.shape)
        for k, v in module.named_parameters()
        if not k.endswith(("bn.weight", "bn.bias"))
    }


def test_fpn_parameters_follow_the_layer_table() -> None:
    b = 2  # unlike the 3 image channels, so that no width can stand in for another
    want = {
        "conv0.0.conv.weight": (b, 3, 3, 3),
        "conv0.1.conv.weight": (b, b, 3, 3),
        "conv1.0.conv.weight": (2 * b, b, 5, 5),
        "conv1.1.conv.weight": (2 * b, 2 * b, 3, 3),
        "conv1.2.conv.weight": (2 * b, 2 * b, 3, 3),
        "conv2.0.conv.weight": (4 * b, 2 * b, 5, 5),
        "conv2.1.conv.weight": (4 * b, 4 * b, 3, 3),
        "conv2.2.conv.weight": (4 * b, 4 * b, 3, 3),
        "conv3.0.conv.weight": (8 * b, 4 * b, 5, 5),
        "conv3.1.conv.weight": (8 * b, 8 * b, 3, 3),
        "conv3.2.conv.weight": (8 * b, 8 * b, 3, 3),
        "inner1.weight": (8 * b, 4 * b, 1, 1),
        "inner1.bias": (8 * b,),
        "inner2.weight": (8 * b, 2 * b, 1, 1),
        "inner2.bias": (8 * b,),
        "inner3.weight": (8 * b, b, 1, 1),
        "inner3.bias": (8 * b,),
        "out1.weight": (8 * b, 8 * b, 1, 1),
        "out2.weight": (4 * b, 8 * b, 3, 3),
        "out3.weight": (2 * b, 8 * b, 3, 3),
        "out4.weight": (b, 8 * b, 3, 3),
    }
    assert _shapes(FPN4(base_channels=b)) == want
    default: Any = FPN4()
    assert default.channels == [64, 32, 16, 8] and default.conv0[0].conv.weight.shape[0] == 8


@pytest.mark.parametrize("mode", ["eval", "eval-grad", "train"])
def test_fpn_equals_its_layer_table(mode: str) -> None:
    torch.manual_seed(0)
    fpn = FPN4(base_channels=2).double()
    _randomise_batchnorm(fpn, 1)
    train = mode == "train"
    fpn.train(train)
    gen = torch.Generator().manual_seed(2)
    x = torch.rand(2, 3, 16, 24, dtype=torch.float64, generator=gen)
    with torch.set_grad_enabled(mode != "eval"):
        got = fpn(x.requires_grad_(mode != "eval"))
    want = _fpn_reference(fpn, x, train)
    assert [tuple(g.shape) for g in got] == [
        (2, 16, 2, 3),
        (2, 8, 4, 6),
        (2, 4, 8, 12),
        (2, 2, 16, 24),
    ]
    assert fpn.channels == [16, 8, 4, 2] and fpn.strides == [8, 4, 2, 1]
    # handed on in the default memory order in every mode
    assert all(g.is_contiguous() for g in got)
    for level, (g, w) in enumerate(zip(got, want)):
        torch.testing.assert_close(
            g.detach(), w.detach(), rtol=1e-10, atol=1e-12, msg=f"pyramid level {level}"
        )
    if mode != "eval":  # the same gradient as the reference's
        weights = [torch.randn(g.shape, generator=gen, dtype=g.dtype) for g in got]
        (grad,) = torch.autograd.grad(
            torch.stack([(g * c).sum() for g, c in zip(got, weights)]).sum(), x
        )
        (ref,) = torch.autograd.grad(
            torch.stack([(w * c).sum() for w, c in zip(want, weights)]).sum(), x
        )
        torch.testing.assert_close(grad, ref, rtol=1e-9, atol=1e-12)


def _reg2d_reference(reg: Any, cost: Tensor, train: bool) -> Tensor:
    """reg2d from the table in :mod:`mvskit.nn.reg2d`, with ``Conv3d`` and
    ``ConvTranspose3d``."""

    def cbr(x: Tensor, block: Any, kernel_depth: int, stride: int) -> Tensor:
        pad = (1, 1, 1) if kernel_depth == 3 else (0, 1, 1)
        y = F.conv3d(x, block.conv.weight, None, (1, stride, stride), pad)
        return F.relu(_bn(y, block.bn, train))

    def dbr(x: Tensor, block: Any) -> Tensor:
        y = F.conv_transpose3d(x, block.conv.weight, None, (1, 2, 2), (0, 1, 1), (0, 1, 1))
        return F.relu(_bn(y, block.bn, train))

    x0 = cbr(cost, reg.conv0, 1, 1)
    x2 = cbr(cbr(x0, reg.conv1, 1, 2), reg.conv2, 3, 1)
    x4 = cbr(cbr(x2, reg.conv3, 1, 2), reg.conv4, 3, 1)
    y = cbr(cbr(x4, reg.conv5, 1, 2), reg.conv6, 3, 1)
    y = x4 + dbr(y, reg.conv7)
    y = x2 + dbr(y, reg.conv9)
    y = x0 + dbr(y, reg.conv11)
    return F.conv3d(y, reg.prob.weight, reg.prob.bias).squeeze(1)


def test_reg2d_parameters_follow_the_layer_table() -> None:
    G, b = 3, 2
    want = {
        "conv0.conv.weight": (b, G, 1, 3, 3),
        "conv1.conv.weight": (2 * b, b, 1, 3, 3),
        "conv2.conv.weight": (2 * b, 2 * b, 3, 3, 3),
        "conv3.conv.weight": (4 * b, 2 * b, 1, 3, 3),
        "conv4.conv.weight": (4 * b, 4 * b, 3, 3, 3),
        "conv5.conv.weight": (8 * b, 4 * b, 1, 3, 3),
        "conv6.conv.weight": (8 * b, 8 * b, 3, 3, 3),
        # transposed convolutions: (in, out, ...)
        "conv7.conv.weight": (8 * b, 4 * b, 1, 3, 3),
        "conv9.conv.weight": (4 * b, 2 * b, 1, 3, 3),
        "conv11.conv.weight": (2 * b, b, 1, 3, 3),
        "prob.weight": (1, b, 1, 1, 1),
        "prob.bias": (1,),
    }
    assert _shapes(Reg2d(in_channels=G, base_channels=b)) == want
    assert Reg2d(in_channels=G).conv0.conv.weight.shape[0] == 8  # default base width


@pytest.mark.parametrize("mode", ["eval", "eval-grad", "train"])
@pytest.mark.parametrize("batch", [1, 2])
def test_reg2d_equals_its_layer_table(mode: str, batch: int) -> None:
    torch.manual_seed(0)
    reg = Reg2d(in_channels=3, base_channels=2).double()
    _randomise_batchnorm(reg, 3)
    assert reg.prob.bias is not None
    with torch.no_grad():
        reg.prob.bias.fill_(0.25)
    train = mode == "train"
    reg.train(train)
    gen = torch.Generator().manual_seed(4)
    cost = torch.randn(batch, 3, 4, 16, 24, dtype=torch.float64, generator=gen)
    cost.requires_grad_(mode != "eval")
    with torch.set_grad_enabled(mode != "eval"):
        got = reg(cost)
    want = _reg2d_reference(reg, cost, train)
    assert got.shape == (batch, 4, 16, 24)
    torch.testing.assert_close(got.detach(), want.detach(), rtol=1e-10, atol=1e-12)
    if mode != "eval":  # the same gradient as the reference's
        weight = torch.randn(got.shape, generator=gen, dtype=got.dtype)
        (grad,) = torch.autograd.grad((got * weight).sum(), cost)
        (ref,) = torch.autograd.grad((want * weight).sum(), cost)
        torch.testing.assert_close(grad, ref, rtol=1e-9, atol=1e-12)
