"""Intra-View Fusion's gated sum ``top + x * a_w * a_h``: gradients when only some inputs
are tracked, and its refusal of each wrong shape."""

from __future__ import annotations

import itertools

import pytest
import torch
from mvskit_icg.ivf_fpn import gated_sum
from torch import nn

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


def _ivf_sum_inputs(seed: int) -> tuple[nn.Conv2d, torch.Tensor, torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    inner = nn.Conv2d(3, 8, 1, bias=True)
    for p in inner.parameters():
        nn.init.normal_(p, generator=gen)
    skip = torch.randn(2, 3, 6, 7, generator=gen)
    top = torch.randn(2, 8, 6, 7, generator=gen)
    a_h, a_w = torch.rand(2, 8, 6, 1, generator=gen), torch.rand(2, 8, 1, 7, generator=gen)
    return inner, skip, top, torch.cat([a_h.flatten(), a_w.flatten()])


@pytest.mark.parametrize("gates_tracked", [False, True])
def test_recomputing_x_from_its_convolution_gives_the_same_gradients(gates_tracked: bool) -> None:
    """``gated_sum(top, inner(skip), ..., inner, skip)`` keeps ``skip`` instead of ``x``
    and recomputes ``x`` in the backward: every gradient to the bit that of keeping it."""
    inner, skip0, top0, flat = _ivf_sum_inputs(3)
    h0, w0 = flat[: 2 * 8 * 6].view(2, 8, 6, 1), flat[2 * 8 * 6 :].view(2, 8, 1, 7)
    weight = torch.randn(2, 8, 6, 7, generator=torch.Generator().manual_seed(4))
    results = []
    for recompute in (False, True):
        inner.zero_grad()
        skip, top = skip0.clone().requires_grad_(), top0.clone().requires_grad_()
        a_h, a_w = (
            h0.clone().requires_grad_(gates_tracked),
            w0.clone().requires_grad_(gates_tracked),
        )
        x = inner(skip)
        extra = (inner, skip) if recompute else ()
        out = gated_sum(top, x, a_h, a_w, *extra)
        (out * weight).sum().backward()
        grads = [skip.grad, top.grad, inner.weight.grad, inner.bias.grad]
        grads += [a_h.grad, a_w.grad] if gates_tracked else []
        results.append([out.detach(), *(g.clone() for g in grads)])  # type: ignore[union-attr]
    for kept, recomputed in zip(*results, strict=True):
        assert torch.equal(recomputed, kept)


def test_the_recomputing_sum_keeps_no_full_size_map_for_the_backward() -> None:
    inner, skip, top, flat = _ivf_sum_inputs(5)
    skip.requires_grad_()
    a_h, a_w = flat[: 2 * 8 * 6].view(2, 8, 6, 1), flat[2 * 8 * 6 :].view(2, 8, 1, 7)
    x = inner(skip)
    saved: dict[bool, list[tuple[int, ...]]] = {False: [], True: []}
    for recompute in (False, True):

        def pack(t: torch.Tensor, into: list[tuple[int, ...]] = saved[recompute]) -> torch.Tensor:
            into.append(tuple(t.shape))
            return t

        with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
            gated_sum(top, x, a_h, a_w, *((inner, skip) if recompute else ()))
    assert tuple(x.shape) in saved[False]
    assert tuple(x.shape) not in saved[True] and tuple(skip.shape) in saved[True]


def test_only_a_pointwise_convolution_is_recomputed() -> None:
    x = torch.zeros(1, 2, 3, 4)
    gates = (torch.zeros(1, 2, 3, 1), torch.zeros(1, 2, 1, 4))
    with pytest.raises(ValueError, match="1x1 nn.Conv2d"):
        gated_sum(x, x, *gates, nn.Conv2d(2, 2, 3, padding=1), x)


def test_under_autocast_x_is_recomputed_at_its_type() -> None:
    """AMP training: the 1x1 convolution ran in bf16 under autocast; the backward, which
    autocast does not cover, recomputes ``x`` in bf16 too, with the same gradients."""
    inner, skip0, top0, flat = _ivf_sum_inputs(6)
    a_h, a_w = flat[: 2 * 8 * 6].view(2, 8, 6, 1), flat[2 * 8 * 6 :].view(2, 8, 1, 7)
    grads = []
    for recompute in (False, True):
        inner.zero_grad()
        skip = skip0.clone().requires_grad_()
        with torch.autocast("cpu", dtype=torch.bfloat16):
            x = inner(skip)
            assert x.dtype == torch.bfloat16
            out = gated_sum(top0, x, a_h, a_w, *((inner, skip) if recompute else ()))
        out.float().sum().backward()
        grads.append([skip.grad, inner.weight.grad, inner.bias.grad])
    for kept, recomputed in zip(*grads, strict=True):
        assert recomputed is not None and kept is not None and torch.equal(recomputed, kept)
