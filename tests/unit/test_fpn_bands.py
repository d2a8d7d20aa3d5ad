"""The in-place top-down sums of the pyramid, formed in bands of rows without autograd,
equal the sums of the full-size maps to the bit."""

from __future__ import annotations

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from mvskit_icg.ivf_fpn import IntraViewFusionFPN

import mvskit.nn.fpn as fpn_module
from mvskit.nn.fpn import FPN4, row_bands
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
def test_banded_sums_equal_one_band_bitwise(
    kind: str, band_pixels: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    net = _pyramids(kind)
    x = torch.rand(2, 3, 32, 24, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        monkeypatch.setattr(fpn_module, "BAND_PIXELS", 1 << 30)  # one band: full-size maps
        whole = net(x)
        monkeypatch.setattr(fpn_module, "BAND_PIXELS", band_pixels)
        banded = net(x)
    assert len(whole) == len(banded) == 4
    for a, b in zip(whole, banded):
        assert torch.equal(a, b)
