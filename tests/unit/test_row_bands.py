"""The in-place sums formed in bands of rows without autograd (the pyramid's top-down
sums, the regularizer's skip sums) equal the sums of the full-size maps.

A wrong band offset or halo moves values by their own size; the convolution library's
choice of another kernel for a band moves them by float rounding only (see
``mvskit.nn.bands``), which is all the comparisons allow."""

from __future__ import annotations

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from mvskit_icg.ivf_fpn import IntraViewFusionFPN

import mvskit.nn.bands as bands_module
from mvskit.nn.bands import row_bands
from mvskit.nn.fpn import FPN4
from mvskit.nn.layers import PlaneDeconvBnReLU3d
from mvskit.nn.reg2d import Reg2d
from tests.icg.test_ivf_is_coord_attn import _randomise


@given(st.integers(0, 300), st.integers(1, 300), st.integers(1, 5000))
def test_row_bands_cover_the_rows_in_order(height: int, width: int, pixels: int) -> None:
    bands = list(row_bands(height, width, pixels))
    rows = [r for band in bands for r in range(height)[band]]
    assert rows == list(range(height))
    assert all(band.stop - band.start >= 1 for band in bands)
    assert all(band.stop - band.start <= max(1, pixels // width) for band in bands)


def _pyramids(kind: str) -> torch.nn.Module:
    torch.manual_seed(0)
    if kind == "plain":
        net: torch.nn.Module = FPN4(base_channels=4)
    else:
        net = IntraViewFusionFPN(IntraViewFusionFPN.Config(base_channels=4), 4)
    gen = torch.Generator().manual_seed(7)
    _randomise(net, gen)  # BatchNorm statistics and all weights away from their defaults
    return net.eval()


@pytest.mark.parametrize("kind", ["plain", "ivf"])
@pytest.mark.parametrize("band_pixels", [1, 50, 24 * 5])
def test_banded_sums_equal_one_band(
    kind: str, band_pixels: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    net = _pyramids(kind)
    x = torch.rand(2, 3, 32, 24, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        monkeypatch.setattr(bands_module, "BAND_PIXELS", 1 << 30)  # one band: full-size maps
        whole = net(x)
        monkeypatch.setattr(bands_module, "BAND_PIXELS", band_pixels)
        banded = net(x)
    assert len(whole) == len(banded) == 4
    for a, b in zip(whole, banded):
        torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("band_pixels", [1, 40, 200])
@pytest.mark.parametrize("batch", [1, 2])
def test_regularizer_skip_sums_in_bands_equal_one_band(
    band_pixels: int, batch: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    torch.manual_seed(0)
    reg = Reg2d(in_channels=4, base_channels=4)
    _randomise(reg, torch.Generator().manual_seed(2))
    reg.eval()
    cost = torch.randn(batch, 4, 3, 16, 24, generator=torch.Generator().manual_seed(5))
    with torch.no_grad():
        monkeypatch.setattr(bands_module, "BAND_PIXELS", 1 << 30)
        whole = reg(cost)
        monkeypatch.setattr(bands_module, "BAND_PIXELS", band_pixels)
        banded = reg(cost)
    torch.testing.assert_close(banded, whole, rtol=1e-5, atol=1e-5)
    tracked = reg(cost)  # with autograd: out of place, the full outputs
    torch.testing.assert_close(tracked.detach(), whole, rtol=1e-4, atol=1e-4)


def test_a_banded_transposed_block_adds_its_output_in_place() -> None:
    torch.manual_seed(0)
    up = PlaneDeconvBnReLU3d(6, 3)
    _randomise(up, torch.Generator().manual_seed(1))
    up.eval()
    x = torch.randn(4, 6, 5, 7)
    skip = torch.randn(4, 3, 10, 14)
    with torch.no_grad():
        want = skip + up(x)
        target = skip.clone()
        got = up.add_to(target, x)
    assert got is target
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)
    # sizes it cannot band: the full output, added out of place with autograd
    odd = torch.randn(4, 3, 11, 14)
    with pytest.raises(RuntimeError):
        up.add_to(odd, x)  # shapes that do not add up are torch's error, as before


@pytest.mark.parametrize(
    "sizes", [(3, 2, 1, 1), (5, 2, 2, 1), (3, 1, 1, 0), (4, 2, 1, 0), (5, 3, 2, 2), (1, 1, 0, 0)]
)
@pytest.mark.parametrize("height", [1, 2, 5])
@pytest.mark.parametrize("band_pixels", [1, 13, 1 << 30])
def test_transposed_blocks_of_any_size_add_in_bands(
    sizes: tuple[int, int, int, int], height: int, band_pixels: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    torch.manual_seed(0)
    up = PlaneDeconvBnReLU3d(5, 3, *sizes)
    _randomise(up, torch.Generator().manual_seed(1))
    up.eval()
    x = torch.randn(4, 5, height, 7, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        full = up(x)
        skip = torch.randn(full.shape, generator=torch.Generator().manual_seed(3))
        want = skip + full
        monkeypatch.setattr(bands_module, "BAND_PIXELS", band_pixels)
        target = skip.clone()
        got = up.add_to(target, x)
    assert got is target  # formed in place, in bands
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)


def test_output_rows_no_input_reaches_are_added_out_of_place() -> None:
    # kernel 3, stride 3, output padding 2: the last two rows are the bias alone
    up = PlaneDeconvBnReLU3d(2, 2, 3, 3, 0, 2)
    _randomise(up, torch.Generator().manual_seed(1))
    up.eval()
    x = torch.randn(1, 2, 3, 4)
    with torch.no_grad():
        full = up(x)
        skip = torch.randn(full.shape)
        got = up.add_to(skip.clone(), x)
    assert full.shape[-2] == 11
    torch.testing.assert_close(got, skip + full, rtol=1e-6, atol=1e-6)
