"""Intra-View Fusion's inference path, its fused accumulation and the bottleneck width.

Without autograd the block applies its gates in place and the pyramid uses
``accumulate(top, inner, skip)``; both are compared with the independent implementation of
the official block (``OfficialIVF``), which has nothing in place.
"""

from __future__ import annotations

import pytest
import torch
from mvskit_icg.ivf_fpn import IntraViewFusionFPN, intra_view_fusion
from torch import nn

from tests.icg.test_ivf_is_coord_attn import OfficialIVF, _randomise


def _pair(channels: int, reduced: int, seed: int) -> tuple[nn.Module, nn.Module]:
    gen = torch.Generator().manual_seed(seed)
    ours, official = intra_view_fusion(channels, reduced), OfficialIVF(channels, reduced)
    _randomise(official, gen)
    ours.load_state_dict(official.state_dict())
    return ours.eval(), official.eval()


@pytest.mark.parametrize("reduced", [3, 16])
def test_inference_path_equals_the_official_block(reduced: int) -> None:
    ours, official = _pair(32, reduced, reduced)
    x = torch.randn(2, 32, 6, 10, generator=torch.Generator().manual_seed(1))
    want = official(x)
    with torch.no_grad():
        got = ours(x.clone())  # in place: the input is the output's storage
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(ours(x), want, rtol=1e-5, atol=1e-6)  # with autograd


def test_accumulate_is_top_plus_the_block_of_the_inner_conv() -> None:
    ours, official = _pair(16, 8, 3)
    gen = torch.Generator().manual_seed(4)
    inner = nn.Conv2d(6, 16, 1, bias=True)
    with torch.no_grad():
        inner.weight.copy_(torch.randn(inner.weight.shape, generator=gen))
        inner.bias.copy_(torch.randn(16, generator=gen))
    skip = torch.randn(2, 6, 5, 9, generator=gen)
    top = torch.randn(2, 16, 5, 9, generator=gen)
    want = top + official(inner(skip))
    with torch.no_grad():
        got = ours.accumulate(top.clone(), inner, skip)
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)


def test_accumulate_in_channels_last_order_gives_the_same_bits() -> None:
    """The pyramid runs channels-last in eval mode, where the gates are laid out
    channels-last too (so the products run along the channels): the sum is the one with
    the gates in their default layout, to the bit."""
    ours, _ = _pair(16, 8, 5)
    gen = torch.Generator().manual_seed(6)
    inner = nn.Conv2d(6, 16, 1, bias=True)
    last = torch.channels_last
    skip = torch.randn(2, 6, 7, 11, generator=gen).contiguous(memory_format=last)
    top = torch.randn(2, 16, 7, 11, generator=gen).contiguous(memory_format=last)
    with torch.no_grad():
        got = ours.accumulate(top.clone(), inner, skip)
        a_h, a_w = ours.gates(inner(skip.mean(3, keepdim=True)), inner(skip.mean(2, keepdim=True)))
        assert a_h.is_contiguous() and a_w.is_contiguous()
        want = top.clone().addcmul_(inner(skip).mul_(a_w), a_h)
    assert got.is_contiguous(memory_format=last)
    assert torch.equal(got, want)


@pytest.mark.parametrize(
    ("reduction", "minimum", "widths"),
    [(32, 8, [8, 8, 8]), (4, 8, [16, 16, 16]), (64, 3, [3, 3, 3]), (2, 20, [32, 32, 32])],
)
def test_bottleneck_is_the_larger_of_the_minimum_and_the_reduced_width(
    reduction: int, minimum: int, widths: list[int]
) -> None:
    """The lateral branches carry ``8b = 64`` channels: ``max(minimum, 64 // reduction)``."""
    config = IntraViewFusionFPN.Config(reduction=reduction, min_reduced_channels=minimum)
    fpn = IntraViewFusionFPN(config, 4)
    assert [lat.conv1.out_channels for lat in fpn.fpn.lateral] == widths
    assert [lat.conv1.in_channels for lat in fpn.fpn.lateral] == [64, 64, 64]


def test_the_pyramid_is_the_same_with_and_without_autograd() -> None:
    torch.manual_seed(0)
    fpn = IntraViewFusionFPN(IntraViewFusionFPN.Config(base_channels=4), 4).eval()
    gen = torch.Generator().manual_seed(5)
    for lat in fpn.fpn.lateral:
        _randomise(lat, gen)
    x = torch.rand(2, 3, 16, 24, generator=gen)
    tracked = fpn(x)
    with torch.no_grad():
        plain = fpn(x)
    for t, p in zip(tracked, plain):
        torch.testing.assert_close(p, t.detach(), rtol=1e-5, atol=1e-6)
