"""Intra-View Fusion is timm's CoordAttn with the right arguments.

An independent implementation of the official block, written from its description
(adaptive average pooling to (h, 1) and (1, w), h_swish(u) = u * ReLU6(u + 3) / 6, gates
from sigmoids, output x * a_w * a_h), is compared with the timm-based block on random
weights and inputs, in eval and in train mode, with identical state-dict layouts.
"""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from mvskit_icg.ivf_fpn import intra_view_fusion
from torch import nn


class OfficialIVF(nn.Module):
    def __init__(self, channels: int, reduced: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(channels, reduced, 1, bias=True)
        self.bn1 = nn.BatchNorm2d(reduced)
        self.conv_h = nn.Conv2d(reduced, channels, 1, bias=True)
        self.conv_w = nn.Conv2d(reduced, channels, 1, bias=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        _, _, h, w = x.shape
        zh = F.adaptive_avg_pool2d(x, (h, 1))
        zw = F.adaptive_avg_pool2d(x, (1, w)).permute(0, 1, 3, 2)
        y = self.bn1(self.conv1(torch.cat([zh, zw], dim=2)))
        y = y * F.relu6(y + 3) / 6
        yh, yw = torch.split(y, [h, w], dim=2)
        a_h = torch.sigmoid(self.conv_h(yh))
        a_w = torch.sigmoid(self.conv_w(yw.permute(0, 1, 3, 2)))
        return x * a_w * a_h


def _randomise(module: nn.Module, gen: torch.Generator) -> None:
    for name, p in module.state_dict().items():
        if name.endswith("num_batches_tracked"):
            continue
        if "running_var" in name:
            p.copy_(torch.rand(p.shape, generator=gen) + 0.5)
        else:
            p.copy_(torch.randn(p.shape, generator=gen) * 0.5)


@pytest.mark.parametrize("train", [False, True])
@pytest.mark.parametrize("shape", [(2, 64, 12, 20), (1, 32, 7, 5)])
def test_coord_attn_reproduces_official_block(train: bool, shape: tuple[int, ...]) -> None:
    gen = torch.Generator().manual_seed(sum(shape) + train)
    channels = shape[1]
    ours, official = intra_view_fusion(channels, 8), OfficialIVF(channels, 8)
    assert list(ours.state_dict()) == list(official.state_dict())
    _randomise(official, gen)
    ours.load_state_dict(official.state_dict())
    ours.train(train)
    official.train(train)
    x = torch.randn(shape, generator=gen)
    a, b = ours(x), official(x)
    torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-6)
    if train:  # batch statistics updated identically
        torch.testing.assert_close(ours.bn1.running_var, official.bn1.running_var)


def test_parameter_shapes_match_official_layout() -> None:
    block = intra_view_fusion(64, 8)
    shapes = {k: tuple(v.shape) for k, v in block.state_dict().items()}
    assert shapes["conv1.weight"] == (8, 64, 1, 1) and shapes["conv1.bias"] == (8,)
    assert shapes["conv_h.weight"] == (64, 8, 1, 1) and shapes["conv_w.bias"] == (64,)
    assert shapes["bn1.running_mean"] == (8,)


@pytest.mark.parametrize("train", [False, True])
@pytest.mark.parametrize("grad", [False, True])
def test_bit_for_bit_timms_coord_attn(train: bool, grad: bool) -> None:
    """The block is timm's ``CoordAttn`` (what the official network builds) without the
    import: same state-dict names in the same order, the same outputs to the bit, with and
    without autograd, and the same BatchNorm updates in train mode."""
    from timm.layers.coord_attn import CoordAttn

    gen = torch.Generator().manual_seed(7 + 2 * train + grad)
    timm_block = CoordAttn(32, rd_channels=8, bias=True, act_layer=nn.Hardswish)
    ours = intra_view_fusion(32, 8)
    assert list(ours.state_dict()) == list(timm_block.state_dict())
    _randomise(timm_block, gen)
    ours.load_state_dict(timm_block.state_dict())
    ours.train(train)
    timm_block.train(train)
    x = torch.randn(2, 32, 9, 14, generator=gen)
    with torch.set_grad_enabled(grad):
        expected = timm_block(x.clone())
        got = ours(x.clone())  # without autograd the block works in place
    assert torch.equal(got, expected)
    assert torch.equal(ours.bn1.running_mean, timm_block.bn1.running_mean)
    assert torch.equal(ours.bn1.running_var, timm_block.bn1.running_var)


def test_the_plugin_does_not_import_timm() -> None:
    """timm loads torchvision (about 120 MiB resident): building an ICG network must not."""
    import subprocess
    import sys

    code = (
        "import sys; from mvskit import CascadeMVSNet, load_config; "
        "CascadeMVSNet(load_config('icg_mvsnet')); "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('timm', 'torchvision')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout
