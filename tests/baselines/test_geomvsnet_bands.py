"""GeoMVSNet's regularizer without autograd: encoder blocks formed in bands of output
rows, skip sums in place in bands, planes a group at a time. Each equals the full-size
computation with autograd (the official op order) up to float rounding, which is all a
band's different convolution kernel may change (``mvskit.nn.bands``); a wrong row offset,
halo or padding moves values by their own size."""

from __future__ import annotations

import inspect
import itertools

import pytest
import torch
from mvskit_baselines.geomvsnet import regnet
from mvskit_baselines.geomvsnet.blocks import GeoBlock3d
from mvskit_baselines.geomvsnet.regnet import GeoRegNet

import mvskit
import mvskit.nn.bands as bands_module
from mvskit.nn.layers import to_plane_major
from mvskit.utils import heap
from tests.baselines.synthetic import plane_batch
from tests.icg.test_ivf_is_coord_attn import _randomise

TOL = dict(rtol=1e-5, atol=1e-5)


def assert_close_to_scale(got: torch.Tensor, want: torch.Tensor) -> None:
    """Equal up to float rounding of values of the map's own scale: the randomised U-Net's
    values grow to thousands, whose rounding differences are far above 1e-5."""
    scale = want.abs().max().item()
    torch.testing.assert_close(got / scale, want / scale, rtol=0, atol=1e-5)


@pytest.mark.parametrize(
    ("stride", "geo", "height", "band_pixels", "channels_last"),
    [
        (s, g, h, p, cl)
        for (s, g, h, p), cl in zip(
            itertools.product([1, 2], [0, 1], [1, 2, 5, 9], [1, 17, 1 << 30]),
            itertools.cycle([True, False, True]),
        )
    ],
)
def test_banded_geometry_block_equals_the_full_block(
    stride: int,
    geo: int,
    height: int,
    band_pixels: int,
    channels_last: bool,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    torch.manual_seed(0)
    block = GeoBlock3d(5, 6, stride, geo)
    _randomise(block, torch.Generator().manual_seed(1))
    block.eval()
    gen = torch.Generator().manual_seed(2)
    volume = torch.randn(2, 5, 3, height, 7, generator=gen)
    prior = torch.rand(2, 1, 3, height, 7, generator=gen)
    x = to_plane_major(volume)
    g = to_plane_major(prior) if geo else None
    if not channels_last:
        x = x.contiguous()
        g = g.contiguous() if g is not None else None
    want = block(x, g, g, 3).detach()  # with autograd: full-size maps
    monkeypatch.setattr(bands_module, "BAND_PIXELS", band_pixels)
    with torch.no_grad():
        got = block(x, g, g, 3)
    assert got.shape == want.shape == (6, 6, -(-height // stride), -(-7 // stride))
    assert got.is_contiguous(memory_format=torch.channels_last) == channels_last
    torch.testing.assert_close(got, want, **TOL)


@pytest.mark.parametrize("prior", [True, False])
@pytest.mark.parametrize(
    ("group_pixels", "band_pixels"), [(1, 1), (16 * 24, 50), (1 << 30, 1 << 30)]
)
def test_regularizer_in_plane_groups_and_bands_equals_the_full_forward(
    prior: bool, group_pixels: int, band_pixels: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    torch.manual_seed(0)
    net = GeoRegNet(4, base_channels=2, prior=prior)
    _randomise(net, torch.Generator().manual_seed(3))
    net.eval()
    gen = torch.Generator().manual_seed(4)
    cost = torch.randn(2, 4, 3, 16, 24, generator=gen)
    p = torch.rand(2, 1, 3, 16, 24, generator=gen) if prior else None
    want = net(cost, p).detach()
    monkeypatch.setattr(regnet, "PLANE_GROUP_PIXELS", group_pixels)
    monkeypatch.setattr(bands_module, "BAND_PIXELS", band_pixels)
    with torch.no_grad():
        got = net(cost, p)
    assert got.shape == (2, 3, 16, 24)
    assert_close_to_scale(got, want)
    # the planes are independent: a plane's logits do not depend on the other planes
    with torch.no_grad():
        alone = net(cost[:1, :, 1:2], p[:1, :, 1:2] if p is not None else None)
    assert_close_to_scale(alone[0, 0], want[0, 1])


def test_inference_returns_freed_heap_memory_after_each_fusion(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Without autograd on the CPU: the cascade asks before each stage's aggregation and
    regularizer, and each fusing stage's aggregator after its fusion network; with
    autograd nothing asks (returned memory would only fault in again)."""
    calls: list[str] = []

    def spy(min_free: int = heap.MIN_FREE) -> bool:
        calls.append(inspect.stack()[1].function)
        return False

    monkeypatch.setattr(heap, "release", spy)
    net = mvskit.build_network("geomvsnet").eval()
    batch = plane_batch(1, 3)
    with torch.no_grad():
        net(batch)
    stages = net.num_stages
    assert calls.count("forward") == stages - 1  # the aggregators of stages 2 .. 4
    assert calls.count("_release_heap") == 2 * stages
    calls.clear()
    net(batch)
    assert calls == []
