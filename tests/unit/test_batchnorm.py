"""BatchNorm on the wide view of a channels-last map: torch's statistics, updates, outputs
and gradients up to rounding, and torch's own forward wherever the view is not taken."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from mvskit.nn import batchnorm
from mvskit.nn.batchnorm import batch_norm, wide_groups


@pytest.fixture(autouse=True)
def _small_maps_too(monkeypatch: pytest.MonkeyPatch, request: pytest.FixtureRequest) -> None:
    """The wide view for the tests' tiny maps as well (below MIN_PIXELS otherwise)."""
    if not request.node.name.startswith("test_small_maps"):
        monkeypatch.setattr(batchnorm, "MIN_PIXELS", 1)


def _pair(channels: int, momentum: float | None) -> tuple[nn.BatchNorm2d, nn.BatchNorm2d]:
    gen = torch.Generator().manual_seed(channels)
    a = nn.BatchNorm2d(channels, momentum=momentum)
    with torch.no_grad():
        a.weight.copy_(0.5 + torch.rand(channels, generator=gen))
        a.bias.copy_(torch.randn(channels, generator=gen))
        a.running_mean.copy_(torch.randn(channels, generator=gen))
        a.running_var.copy_(1.0 + torch.rand(channels, generator=gen))
    b = nn.BatchNorm2d(channels, momentum=momentum)
    b.load_state_dict(a.state_dict())
    return a.train(), b.train()


def _map(shape: tuple[int, ...], seed: int, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    x = 3.0 * torch.randn(shape, generator=gen, dtype=dtype) + 1.0
    return x.contiguous(memory_format=torch.channels_last)


@pytest.mark.parametrize("momentum", [0.1, None])
@pytest.mark.parametrize("shape", [(8, 10, 16, 24), (4, 20, 8, 12), (2, 3, 8, 8), (3, 12, 5, 4)])
def test_torch_batchnorm_up_to_rounding(shape: tuple[int, ...], momentum: float | None) -> None:
    ours, theirs = _pair(shape[1], momentum)
    x = _map(shape, seed=shape[1])
    assert wide_groups(x) is not None
    xa, xb = x.clone().requires_grad_(), x.clone().requires_grad_()
    g = _map(shape, seed=7)
    for step in range(2):  # the second step reads the first's running statistics
        ya, yb = batch_norm(xa, ours), theirs(xb)
        assert ya.is_contiguous(memory_format=torch.channels_last)
        torch.testing.assert_close(ya, yb, rtol=1e-5, atol=1e-5)
        ga = torch.autograd.grad(ya, (xa, ours.weight, ours.bias), g)
        gb = torch.autograd.grad(yb, (xb, theirs.weight, theirs.bias), g)
        for mine, want in zip(ga, gb):
            torch.testing.assert_close(mine, want, rtol=1e-4, atol=1e-4)
        for name in ("running_mean", "running_var"):
            torch.testing.assert_close(getattr(ours, name), getattr(theirs, name))
        assert int(ours.num_batches_tracked) == int(theirs.num_batches_tracked) == step + 1


def test_closer_to_float64_than_torch_channels_last_kernel() -> None:
    ours, theirs = _pair(10, 0.1)
    x = _map((8, 10, 64, 96), seed=3)
    exact = nn.BatchNorm2d(10).double().train()
    exact.load_state_dict(theirs.state_dict())
    with torch.no_grad():
        want = exact(x.double())
        err = (batch_norm(x, ours).double() - want).norm() / want.norm()
        torch_err = (theirs(x).double() - want).norm() / want.norm()
    assert err < 1e-5
    assert err <= torch_err


def test_gradcheck_in_float64_and_the_affine_gradients() -> None:
    bn = nn.BatchNorm2d(3).double().train()
    x = _map((2, 3, 4, 4), seed=1, dtype=torch.float64).requires_grad_()
    assert wide_groups(x) == 8
    assert torch.autograd.gradcheck(lambda x: batch_norm(x, bn), (x,))
    y = batch_norm(x, bn)
    gy = torch.randn_like(y)
    grad_w, grad_b = torch.autograd.grad(y, (bn.weight, bn.bias), gy)
    with torch.no_grad():
        mean = x.mean((0, 2, 3), keepdim=True)
        var = x.var((0, 2, 3), unbiased=False, keepdim=True)
        xhat = (x - mean) / torch.sqrt(var + bn.eps)
    torch.testing.assert_close(grad_w, (gy * xhat).sum((0, 2, 3)))
    torch.testing.assert_close(grad_b, gy.sum((0, 2, 3)))


def test_a_map_without_gradient_still_trains_the_affine_parameters() -> None:
    ours, theirs = _pair(10, 0.1)
    x = _map((2, 10, 8, 8), seed=5)
    ga = torch.autograd.grad(batch_norm(x, ours).square().sum(), (ours.weight, ours.bias))
    gb = torch.autograd.grad(theirs(x).square().sum(), (theirs.weight, theirs.bias))
    for mine, want in zip(ga, gb):
        torch.testing.assert_close(mine, want, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize(
    "case", ["default order", "width 16", "eval", "no running stats", "odd pixel count", "off"]
)
def test_the_module_forward_wherever_the_wide_view_is_not_taken(
    case: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    C = 16 if case == "width 16" else 10
    ours, theirs = _pair(C, 0.1)
    shape = (1, C, 3, 3) if case == "odd pixel count" else (2, C, 4, 4)
    x = _map(shape, seed=2)
    if case == "default order":
        x = x.contiguous()
    if case == "eval":
        ours.eval(), theirs.eval()
    if case == "no running stats":
        ours.track_running_stats = theirs.track_running_stats = False
    if case == "off":
        assert wide_groups(x) == 4
        monkeypatch.setattr(batchnorm, "WIDE_VIEW", False)
    assert torch.equal(batch_norm(x, ours), theirs(x))
    assert torch.equal(ours.running_mean, theirs.running_mean)


def test_small_maps_take_the_module_forward_at_the_default_threshold() -> None:
    small = _map((2, 10, 8, 8), seed=1)
    large = _map((2, 10, 128, 64), seed=1)
    assert 2 * 8 * 8 < batchnorm.MIN_PIXELS <= 2 * 128 * 64
    assert wide_groups(small) is None
    assert wide_groups(large) == 4
