"""OpenCV remap semantics: bit-exact against the installed cv2.remap (OpenCV 5 exact
weights, OpenCV 4 positions at 1/32 px)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from mvskit.fusion.loop import REMAP_MODE
from mvskit.fusion.remap import PaddedImages, _fma, remap_bilinear


def _positions(rng: np.random.Generator, S: int, H: int, W: int, n: int) -> tuple[np.ndarray, ...]:
    x = (rng.random((S, n)) * (W + 6) - 3).astype(np.float32)
    y = (rng.random((S, n)) * (H + 6) - 3).astype(np.float32)
    x[:, :8] = np.array([-1.0, -0.5, 0.0, W - 1, W - 0.5, W, -2.0, W + 1.0], np.float32)
    y[:, 8:12] = np.array([-1.0, -0.25, H - 1, H - 0.75], np.float32)
    return x, y


@pytest.mark.parametrize("shape", [(2, 7, 9), (3, 16, 5)])
def test_matches_cv2_remap_to_the_bit(shape: tuple[int, int, int]) -> None:
    rng = np.random.default_rng(sum(shape))
    S, H, W = shape
    img = (rng.random(shape) * 600 + 400).astype(np.float32)
    img[0, 0, 0] = 0.0  # a zero tap among the values
    x, y = _positions(rng, S, H, W, 4000)
    t = torch.from_numpy
    got = remap_bilinear(t(img), t(x), t(y), REMAP_MODE).numpy()
    want = np.stack(
        [
            cv2.remap(
                img[s], x[s].reshape(40, 100), y[s].reshape(40, 100), cv2.INTER_LINEAR
            ).ravel()
            for s in range(S)
        ]
    )
    assert np.array_equal(got, want)


def test_emulated_and_native_fma_agree() -> None:
    g = torch.Generator().manual_seed(3)
    a, b, c = (torch.rand(5000, generator=g) * s for s in (1.0, 900.0, 900.0))
    emulated = torch.addcmul(c.double(), a.double(), b.double()).float()
    assert torch.equal(_fma(a, b, c, exact=True), emulated)


def test_non_finite_and_far_positions_give_zero() -> None:
    img = torch.full((1, 4, 5), 7.0)
    x = torch.tensor([[float("nan"), float("inf"), -float("inf"), 1e30, -1e30, 2.0]])
    y = torch.tensor([[1.0, 1.0, 1.0, 1.0, 1.0, 1e20]])
    for mode in ("opencv5", "opencv4"):
        assert remap_bilinear(img, x, y, mode).tolist() == [[0.0] * 6]


def test_partly_outside_blends_with_zero() -> None:
    img = torch.full((1, 3, 3), 8.0)
    x = torch.tensor([[-0.5, 2.25, 1.0]])
    y = torch.tensor([[1.0, 1.0, -0.75]])
    assert remap_bilinear(img, x, y).tolist() == [[4.0, 6.0, 2.0]]


def test_opencv4_quantises_to_a_32nd_of_a_pixel() -> None:
    rng = np.random.default_rng(5)
    img = torch.from_numpy((rng.random((1, 12, 14)) * 500 + 300).astype(np.float32))
    x = torch.from_numpy((rng.random((1, 3000)) * 13).astype(np.float32))
    y = torch.from_numpy((rng.random((1, 3000)) * 11).astype(np.float32))
    snapped_x, snapped_y = torch.round(x * 32) / 32, torch.round(y * 32) / 32
    v4 = remap_bilinear(img, x, y, "opencv4")
    assert torch.equal(v4, remap_bilinear(img, snapped_x, snapped_y, "opencv4"))
    exact = remap_bilinear(img, snapped_x, snapped_y, "opencv5")
    assert torch.allclose(v4, exact, rtol=1e-6, atol=0)
    assert not torch.equal(v4, remap_bilinear(img, x, y, "opencv5"))


def test_bad_shapes_and_modes_are_named() -> None:
    padded = PaddedImages(torch.zeros(2, 3, 3))
    with pytest.raises(ValueError, match=r"S = 2"):
        remap_bilinear(padded, torch.zeros(3, 4), torch.zeros(3, 4))
    with pytest.raises(ValueError, match="opencv5"):
        remap_bilinear(padded, torch.zeros(2, 4), torch.zeros(2, 4), "cubic")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"\(S, H, W\)"):
        PaddedImages(torch.zeros(3, 3))
