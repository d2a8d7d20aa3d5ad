"""Bilinear x2 upsampling with the separable backward: torch's values, torch's gradient,
both by the compiled loop (CPU) and by the tensor operations (``COMPILED_BACKWARD`` off,
as on other devices)."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from mvskit.nn import upsample
from mvskit.nn.upsample import upsample2x, upsample2x_backward


def _torch_up(x: torch.Tensor) -> torch.Tensor:
    return F.interpolate(x, scale_factor=2.0, mode="bilinear", align_corners=True)


@pytest.mark.parametrize("size", [(1, 1), (1, 5), (4, 1), (3, 7), (16, 24), (9, 2)])
@pytest.mark.parametrize(("compiled", "threads"), [(True, 1), (True, 2), (False, 1)])
def test_values_bit_for_bit_and_the_gradient_of_torch(
    monkeypatch, size: tuple[int, int], compiled: bool, threads: int
) -> None:
    monkeypatch.setattr(upsample, "COMPILED_BACKWARD", compiled)
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        _check_against_torch(size)
    finally:
        torch.set_num_threads(previous)


def _check_against_torch(size: tuple[int, int]) -> None:
    gen = torch.Generator().manual_seed(sum(size))
    x = torch.randn(2, 3, *size, generator=gen, requires_grad=True)
    ours, theirs = upsample2x(x), _torch_up(x)
    assert torch.equal(ours, theirs)
    g = torch.randn(ours.shape, generator=gen)
    (mine,) = torch.autograd.grad(ours, x, g)
    (want,) = torch.autograd.grad(theirs, x, g)
    torch.testing.assert_close(mine, want, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("compiled", [True, False])
def test_gradcheck_in_float64(monkeypatch, compiled: bool) -> None:
    monkeypatch.setattr(upsample, "COMPILED_BACKWARD", compiled)
    x = torch.randn(1, 2, 5, 6, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(upsample2x, (x,))


@pytest.mark.parametrize("compiled", [True, False])
def test_a_non_contiguous_gradient_and_no_autograd(monkeypatch, compiled: bool) -> None:
    monkeypatch.setattr(upsample, "COMPILED_BACKWARD", compiled)
    gen = torch.Generator().manual_seed(1)
    g = torch.randn(2, 10, 12, 3, generator=gen).permute(0, 3, 1, 2)  # (2, 3, 10, 12)
    x = torch.randn(2, 3, 5, 6, generator=gen, requires_grad=True)
    (want,) = torch.autograd.grad(_torch_up(x), x, g)
    torch.testing.assert_close(upsample2x_backward(g), want, rtol=1e-5, atol=1e-6)
    with torch.no_grad():
        assert torch.equal(upsample2x(x), _torch_up(x))


def test_refuses_other_than_four_dimensional_maps() -> None:
    with pytest.raises(ValueError, match=r"\(N, C, h, w\) maps, got shape \(2, 3, 4\)"):
        upsample2x(torch.zeros(2, 3, 4))


def test_half_type_gradients_take_torchs_backward() -> None:
    x = torch.randn(1, 2, 4, 6, dtype=torch.bfloat16, requires_grad=True)
    g = torch.randn(1, 2, 8, 12, dtype=torch.bfloat16)
    (want,) = torch.autograd.grad(_torch_up(x), x, g)
    assert torch.equal(upsample2x_backward(g), want)
