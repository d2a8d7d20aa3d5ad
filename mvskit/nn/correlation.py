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
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from mvskit.nn.layers import grouped_mean
from mvskit.utils.shapes import ShapeChecker


def group_correlation(ref: Tensor, warped: Tensor, groups: int) -> Tensor:
    """:math:`(B, C, h, w)`, :math:`(B, S, C, D, h, w)` -> :math:`(B, S, G, D, h, w)`."""
    chk = ShapeChecker()
    chk.check(ref, "ref", ("B", "C", "H", "W"))
    chk.check(warped, "warped", ("B", "S", "C", "D", "H", "W"))
    B, C, H, W = ref.shape
    if C % groups:
        raise ValueError(f"{C} channels cannot be split into {groups} equal groups")
    if torch.is_grad_enabled() and (ref.requires_grad or warped.requires_grad):
        return grouped_mean(warped * ref.view(B, 1, C, 1, H, W), 2, groups)
    # without autograd, one group at a time: the temporary is 1/G of the warped volume
    k = C // groups
    out = warped.new_empty(B, warped.shape[1], groups, *warped.shape[3:])
    for g in range(groups):
        part = warped[:, :, g * k : (g + 1) * k] * ref[:, None, g * k : (g + 1) * k, None]
        torch.mean(part, dim=2, out=out[:, :, g])
        del part
    return out


def softmax_view_weights(correlation: Tensor, temperature: float, channels: int) -> Tensor:
    """:math:`(B, S, G, D, h, w)` -> per-source weights :math:`(B, S, D, h, w)`."""
    return torch.softmax(correlation.sum(2) / temperature, dim=2) / math.sqrt(channels)


def weighted_view_mean(correlation: Tensor, weights: Tensor, eps: float = 1e-8) -> Tensor:
    """``(sum_i a_i cor_i) / (eps + sum_i a_i)`` over sources, in source order.

    Args:
        correlation: :math:`(B, S, G, D, h, w)`.
        weights: :math:`(B, S, D, h, w)`.
    """
    weight_sum = eps + weights[:, 0]
    fused = weights[:, 0].unsqueeze(1) * correlation[:, 0]
    inplace = not torch.is_grad_enabled()
    for i in range(1, correlation.shape[1]):
        term = weights[:, i].unsqueeze(1) * correlation[:, i]
        if inplace:  # same operations, without a new accumulator per source
            weight_sum.add_(weights[:, i])
            fused.add_(term)
        else:
            weight_sum = weight_sum + weights[:, i]
            fused = fused + term
        del term
    return fused.div_(weight_sum.unsqueeze(1)) if inplace else fused / weight_sum.unsqueeze(1)
