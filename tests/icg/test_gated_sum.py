"""Intra-View Fusion's gated sum ``top + x * a_w * a_h``: gradients when only some inputs
are tracked, and its refusal of each wrong shape."""

from __future__ import annotations

import itertools

import pytest
import torch
from mvskit_icg.ivf_fpn import gated_sum

F64 = torch.float64
N, C, H, W = 2, 3, 4, 5


def _inputs() -> tuple[torch.Tensor, ...]:
    gen = torch.Generator().manual_seed(7)
    return (
        torch.randn(N, C, H, W, generator=gen, dtype=F64),
        torch.randn(N, C, H, W, generator=gen, dtype=F64),
        torch.rand(N, C, H, 1, generator=gen, dtype=F64),
        torch.rand(N, C, 1, W, generator=gen, dtype=F64),
    )


TRACKED = [m for m in itertools.product((False, True), repeat=4) if any(m)]


@pytest.mark.parametrize(
    "tracked",
    TRACKED,
    ids=lambda m: "+".join(n for n, t in zip(("top", "x", "a_h", "a_w"), m) if t),
)
def test_gradients_of_the_tracked_inputs_equal_the_composition(tracked: tuple[bool, ...]) -> None:
    """Each subset of (top, x, a_h, a_w) tracked: the same gradients as the plain
    expression, and none for the others."""
    ours = [t.clone().requires_grad_(r) for t, r in zip(_inputs(), tracked)]
    plain = [t.clone().requires_grad_(r) for t, r in zip(_inputs(), tracked)]
    weight = torch.randn(N, C, H, W, generator=torch.Generator().manual_seed(8), dtype=F64)
    (gated_sum(*ours) * weight).sum().backward()
    top, x, a_h, a_w = plain
    ((top + x * a_w * a_h) * weight).sum().backward()
    for a, b, r in zip(ours, plain, tracked):
        if r:
            assert a.grad is not None and b.grad is not None
            torch.testing.assert_close(a.grad, b.grad, rtol=1e-12, atol=1e-12)
        else:
            assert a.grad is None


@pytest.mark.parametrize(
    "wrong",
    [
        {"top": (N, C, H, W + 1)},
        {"a_h": (N, C, H + 1, 1)},
        {"a_h": (N, C, H, 2)},
        {"a_w": (N, C, 1, W + 1)},
        {"a_w": (N, C + 1, 1, W)},
    ],
    ids=lambda d: next(iter(d)) + str(next(iter(d.values()))),
)
def test_each_wrong_shape_is_refused_with_all_shapes(wrong: dict[str, tuple[int, ...]]) -> None:
    shapes = {"top": (N, C, H, W), "a_h": (N, C, H, 1), "a_w": (N, C, 1, W)} | wrong
    with pytest.raises(ValueError) as err:
        gated_sum(
            torch.zeros(shapes["top"]),
            torch.zeros(N, C, H, W),
            torch.zeros(shapes["a_h"]),
            torch.zeros(shapes["a_w"]),
        )
    message = str(err.value)
    assert f"(N, C, H, W) = {(N, C, H, W)}" in message
    for name, shape in shapes.items():
        assert f"{name} {shape}" in message
