"""The input gradient of the plane sweep's bilinear sampling (``mvskit.geometry.warping``):
torch's ``grid_sample`` gradient, formed by the compiled scatter."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from hypothesis import given, settings
from hypothesis import strategies as st

from mvskit.geometry import warping
from mvskit.geometry.warping import plane_sweep, sample, sample_grad_input


def _torch_grad(x: torch.Tensor, grid: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
    x = x.detach().requires_grad_()
    y = F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=True)
    return torch.autograd.grad(y, x, g)[0]


def _grid(n: int, h: int, w: int, dtype: torch.dtype, seed: int) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    grid = (torch.rand(n, h, w, 2, generator=gen, dtype=dtype) * 2.6 - 1.3).contiguous()
    # the corners and edges of the map exactly, non-finite points, far outside
    flat = grid.view(-1, 2)
    special = [(-1, -1), (1, 1), (-1, 1), (1, -1), (0, 1), (1, 0), (float("nan"), 0)]
    special += [(0, float("inf")), (-float("inf"), 0), (5, 5), (-5, 0.5)]
    for i, p in enumerate(special[: flat.shape[0]]):
        flat[i] = torch.tensor(p, dtype=dtype)
    return grid


@pytest.mark.parametrize(
    "shape",
    [(1, 1, 1, 1, 3, 4), (2, 3, 5, 7, 6, 9), (3, 8, 16, 24, 20, 12), (2, 2, 1, 9, 4, 4)],
)
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_the_gradient_is_torchs(shape: tuple[int, ...], dtype: torch.dtype) -> None:
    n, c, hs, ws, ho, wo = shape
    gen = torch.Generator().manual_seed(1)
    x = torch.randn(n, c, hs, ws, generator=gen, dtype=dtype)
    g = torch.randn(n, c, ho, wo, generator=gen, dtype=dtype)
    grid = _grid(n, ho, wo, dtype, seed=2)
    ref = _torch_grad(x, grid, g)
    mine = sample_grad_input(g, grid, tuple(x.shape))
    assert mine.dtype == dtype and mine.shape == x.shape
    tol = 1e-6 if dtype == torch.float32 else 1e-13
    torch.testing.assert_close(mine, ref, rtol=tol, atol=tol * float(ref.abs().max()))


@settings(max_examples=30, deadline=None)
@given(
    n=st.integers(1, 3),
    c=st.integers(1, 4),
    hs=st.integers(1, 9),
    ws=st.integers(1, 9),
    ho=st.integers(1, 7),
    wo=st.integers(1, 7),
    seed=st.integers(0, 2**16),
)
def test_the_gradient_is_torchs_for_any_sizes(
    n: int, c: int, hs: int, ws: int, ho: int, wo: int, seed: int
) -> None:
    gen = torch.Generator().manual_seed(seed)
    x = torch.randn(n, c, hs, ws, generator=gen, dtype=torch.float64)
    g = torch.randn(n, c, ho, wo, generator=gen, dtype=torch.float64)
    grid = _grid(n, ho, wo, torch.float64, seed)
    ref = _torch_grad(x, grid, g)
    torch.testing.assert_close(
        sample_grad_input(g, grid, tuple(x.shape)), ref, rtol=1e-12, atol=1e-12
    )


def test_sample_differentiates_with_the_scatter_on_any_thread_count() -> None:
    gen = torch.Generator().manual_seed(3)
    x = torch.randn(5, 4, 12, 16, generator=gen, requires_grad=True)
    grid = _grid(5, 10, 8, torch.float32, seed=4)
    g = torch.randn(5, 4, 10, 8, generator=gen)
    y = sample(x, grid)
    assert type(y.grad_fn).__name__ == "_SampleBackward"
    # the forward is grid_sample's, to the bit
    torch.testing.assert_close(
        y, F.grid_sample(x, grid, align_corners=True), rtol=0, atol=0, equal_nan=True
    )
    ref = _torch_grad(x, grid, g)
    threads = torch.get_num_threads()
    try:
        for t in (1, 2, 3):
            torch.set_num_threads(t)
            (mine,) = torch.autograd.grad(sample(x, grid), x, g)
            torch.testing.assert_close(mine, ref, rtol=1e-6, atol=1e-6)
    finally:
        torch.set_num_threads(threads)


def test_a_gradient_of_the_gradient_is_refused() -> None:
    x = torch.randn(1, 2, 5, 6, requires_grad=True)
    y = sample(x, _grid(1, 3, 4, torch.float32, seed=7))
    (g,) = torch.autograd.grad(y.square().sum(), x, create_graph=True)
    with pytest.raises(RuntimeError, match="once_differentiable|double backward|twice"):
        g.sum().backward()


def test_torchs_backward_where_the_scatter_does_not_apply(monkeypatch) -> None:
    x = torch.randn(2, 3, 6, 7, requires_grad=True)
    grid = _grid(2, 4, 5, torch.float32, seed=5)
    # a grid that needs a gradient, a half type, no autograd, the switch off
    assert type(sample(x, grid.requires_grad_()).grad_fn).__name__ != "_SampleBackward"
    grid = grid.detach()
    half = sample(x.detach().bfloat16().requires_grad_(), grid.bfloat16())
    assert type(half.grad_fn).__name__ != "_SampleBackward"
    with torch.no_grad():
        assert sample(x, grid).grad_fn is None
    monkeypatch.setattr(warping, "SCATTER_BACKWARD", False)
    assert type(sample(x, grid).grad_fn).__name__ != "_SampleBackward"
    with pytest.raises(ValueError, match="CPU float32 or float64"):
        sample_grad_input(torch.zeros(2, 3, 4, 5, dtype=torch.bfloat16), grid, (2, 3, 6, 7))


def test_the_plane_sweep_gradient_reaches_the_sources_as_torchs() -> None:
    gen = torch.Generator().manual_seed(6)
    B, S, C, H, W, D = 2, 2, 4, 12, 16, 3
    src = torch.randn(B, S, C, H, W, generator=gen, requires_grad=True)
    proj = torch.eye(4).repeat(B, S, 1, 1)
    proj[..., 0, 3] = torch.tensor([[1.5, -2.0], [0.5, 3.0]]) * 10
    hyp = 5.0 + torch.rand(B, D, H, W, generator=gen)
    g = torch.randn(B, S, C, D, H, W, generator=gen)
    (mine,) = torch.autograd.grad(plane_sweep(src, proj, hyp), src, g)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(warping, "SCATTER_BACKWARD", False)
        (ref,) = torch.autograd.grad(plane_sweep(src, proj, hyp), src, g)
    torch.testing.assert_close(mine, ref, rtol=1e-6, atol=1e-6)
