"""Group-wise correlation and softmax view weighting (MVSTER's epipolar attention, also
ICG-MVSNet's and GeoMVSNet's view aggregation).

For reference feature ``f`` :math:`(B, C, h, w)` and warped source ``w_i``
:math:`(B, C, D, h, w)`:

1. ``cor_i`` = mean of ``w_i * f`` over each of G contiguous channel groups,
   :math:`(B, G, D, h, w)`;
2. ``a_i = softmax_D(sum_g cor_i / T) / sqrt(C)`` -> :math:`(B, D, h, w)`, one weight per
   pixel and hypothesis (``C`` the feature channels, not ``G``);
3. ``fused = (sum_i a_i cor_i) / (1e-8 + sum_i a_i)``, accumulated in source order.

The ``1/sqrt(C)`` cancels except against the ``1e-8``; it is kept to stay faithful to the
reference implementations. Samples that fell outside a source are zeros and take part.

Under autograd, step 1 is one autograd function (the forward is the inference loop over
groups; the backward forms the warped volume's gradient with one broadcast product and
the reference's gradient channel by channel), so no product volume of the warped size is
kept or reduced over non-adjacent axes.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any, cast

import torch
from torch import Tensor

from mvskit.nn.layers import grouped_mean
from mvskit.utils.shapes import ShapeChecker


def group_correlation(ref: Tensor, warped: Tensor, groups: int) -> Tensor:
    """:math:`(B, C, h, w)`, :math:`(B, S, C, D, h, w)` -> :math:`(B, S, G, D, h, w)`."""
    chk = ShapeChecker()
    chk.check(ref, "ref", ("B", "C", "H", "W"))
    chk.check(warped, "warped", ("B", "S", "C", "D", "H", "W"))
    C = ref.shape[1]
    if C % groups:
        raise ValueError(f"{C} channels cannot be split into {groups} equal groups")
    if torch.is_grad_enabled() and (ref.requires_grad or warped.requires_grad):
        return cast(Tensor, _GroupCorrelation.apply(ref, warped, groups))
    return _correlate(ref, warped, groups)


def _correlate(ref: Tensor, warped: Tensor, groups: int) -> Tensor:
    """One group at a time: the temporary is 1/G of the warped volume. While torch
    compiles or exports a graph, one product and one mean over all groups (the same
    values; a graph plans its own memory, and the loop's slices would multiply its
    operators)."""
    C = ref.shape[1]
    k = C // groups
    if torch.compiler.is_compiling():
        return grouped_mean(warped * ref[:, None, :, None], 2, groups)
    out = warped.new_empty(warped.shape[0], warped.shape[1], groups, *warped.shape[3:])
    for g in range(groups):
        part = warped[:, :, g * k : (g + 1) * k] * ref[:, None, g * k : (g + 1) * k, None]
        torch.mean(part, dim=2, out=out[:, :, g])
        del part
    return out


class _GroupCorrelation(torch.autograd.Function):
    """Group correlation with a backward that never forms a full product volume for the
    reference's gradient: per channel, the product of one warped channel with its group's
    gradient, reduced over sources and hypotheses."""

    @staticmethod
    def forward(ctx: Any, ref: Tensor, warped: Tensor, groups: int) -> Tensor:
        ctx.save_for_backward(ref, warped)
        ctx.groups = groups
        return _correlate(ref, warped, groups)

    @staticmethod
    def backward(ctx: Any, grad: Tensor) -> tuple[Tensor | None, ...]:
        ref, warped = ctx.saved_tensors
        G = ctx.groups
        B, S, C, D, H, W = warped.shape
        k = C // G
        scaled = grad / k  # (B, S, G, D, h, w): the mean's 1/k
        g_ref = g_warped = None
        if ctx.needs_input_grad[1]:
            g_warped = (scaled.unsqueeze(3) * ref.view(B, 1, G, k, 1, H, W)).view(B, S, C, D, H, W)
        if ctx.needs_input_grad[0]:
            g_ref = ref.new_empty(B, C, H, W)
            for c in range(C):
                torch.sum(warped[:, :, c] * scaled[:, :, c // k], dim=(1, 2), out=g_ref[:, c])
        return g_ref, g_warped, None


def softmax_view_weights(correlation: Tensor, temperature: float, channels: int) -> Tensor:
    """:math:`(B, S, G, D, h, w)` -> per-source weights :math:`(B, S, D, h, w)`."""
    return torch.softmax(correlation.sum(2) / temperature, dim=2) / math.sqrt(channels)


def weighted_view_mean(correlation: Tensor, weights: Tensor, eps: float = 1e-8) -> Tensor:
    """``(sum_i a_i cor_i) / (eps + sum_i a_i)`` over sources, in source order.

    Args:
        correlation: :math:`(B, S, G, D, h, w)`.
        weights: :math:`(B, S, D, h, w)`.
    """
    # the sources as one unbind, not a select each: under autograd, one gradient of the
    # whole input is assembled once, where each select's backward would write a full-size
    # zero gradient of its own (the same values, in 0.4-0.7x the time)
    cors, ws = correlation.unbind(1), weights.unbind(1)
    weight_sum = eps + ws[0]
    fused = ws[0].unsqueeze(1) * cors[0]
    inplace = not torch.is_grad_enabled()
    for i in range(1, len(cors)):
        term = ws[i].unsqueeze(1) * cors[i]
        if inplace:  # same operations, without a new accumulator per source
            weight_sum.add_(ws[i])
            fused.add_(term)
        else:
            weight_sum = weight_sum + ws[i]
            fused = fused + term
        del term
    return fused.div_(weight_sum.unsqueeze(1)) if inplace else fused / weight_sum.unsqueeze(1)


def streamed_view_mean(
    ref: Tensor, sources: Iterable[Tensor], groups: int, temperature: float, eps: float = 1e-8
) -> Tensor:
    """:func:`group_correlation`, :func:`softmax_view_weights` and
    :func:`weighted_view_mean` of sources visited one at a time, without autograd: the same
    operations in the same order, so the same values to the bit, with one source's warped
    volume and correlation alive at a time.

    Args:
        ref: :math:`(B, C, h, w)`.
        sources: each source's warped volume :math:`(B, 1, C, D, h, w)`, in source order.
    """
    fused: Tensor | None = None
    weight_sum: Tensor | None = None
    for warped in sources:
        cor = group_correlation(ref, warped, groups)
        del warped
        a = softmax_view_weights(cor, temperature, ref.shape[1])[:, 0]
        # the weighted correlation in place of the correlation (a product's operands
        # commute exactly): no fresh volume per source, whose pages would fault in
        term = cor[:, 0].mul_(a.unsqueeze(1))
        del cor
        if fused is None or weight_sum is None:
            weight_sum, fused = eps + a, term
        else:
            weight_sum.add_(a)
            fused.add_(term)
        del term
    if fused is None or weight_sum is None:
        raise ValueError("streamed_view_mean needs at least one source")
    return fused.div_(weight_sum.unsqueeze(1))
