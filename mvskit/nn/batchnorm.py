"""Training-mode BatchNorm of channels-last maps whose width is not a multiple of eight.

torch's CPU BatchNorm of a channels-last :math:`(N, C, H, W)` map vectorises along the
channels. At a width that is not a multiple of the vector width (eight floats with AVX2),
such as the cost-volume widths 10 and 20 of the cascade regularizers, it runs 2-4x slower
than on the same map in the default order. On the wide view below, the forward and
backward of a ``(8, 10, 128, 192)`` map take 14 against torch's 39 ms here
(``benchmarks/bench_train_ops.py``).

:func:`batch_norm` works on a wider view of the same memory. The memory of a
channels-last map is the matrix :math:`(N H W, C)`. Read as :math:`(N H W / g, g C)`, one
row holds ``g`` consecutive pixels, and ``g C`` is a multiple of eight. So each channel is
``g`` columns of the wide view, each column covering an equal share of its pixels.

- **Statistics.** torch's own kernel (``batch_norm_update_stats``) gives each column's mean
  and variance. The channel's statistics pool its ``g`` columns: the mean is the mean of
  the column means, and the variance is the mean of the column variances plus the
  variance of the column means. That is exact for equal counts.
- **Normalisation.** ``y = x * (w / s) + (b - m w / s)``, one multiply-add per element over
  the wide view, with ``s = sqrt(var + eps)``.
- **Backward.** torch's eval-mode BatchNorm backward over the wide view gives the two sums
  the gradient needs per column. These are ``sum(dy)`` and ``sum(dy * xhat)``, which are
  also the gradients of the bias and the weight. Folded to the channels, they give
  ``dx = w / s * (dy - sum(dy) / M - xhat * sum(dy * xhat) / M)``, written as two
  multiply-adds.

The running statistics are updated as :class:`torch.nn.BatchNorm2d` updates them: the
momentum, or the cumulative average when ``momentum`` is ``None``, with the unbiased
variance, and ``num_batches_tracked`` advanced by one. The values differ from torch's
only in rounding: on a ``(8, 10, 128, 192)`` map with mean 1 and standard deviation 3,
the outputs are within a relative L2 error of 2.4e-6 of a float64 BatchNorm, against
1.6e-5 for torch's channels-last kernel.

Other maps take the module's own forward: default-order or half-type maps, maps whose
width is already a multiple of eight, small maps (fewer than :data:`MIN_PIXELS` pixels per
channel), maps that are not on the CPU, eval mode, modules
without affine parameters or running statistics, and graphs being compiled or exported;
and every map while :data:`WIDE_VIEW` is ``False``.
"""

from __future__ import annotations

import math
from typing import Any, cast

import torch
from torch import Tensor, nn
from torch.autograd.function import once_differentiable

#: floats per vector register that torch's channels-last kernel vectorises over (AVX2)
VECTOR_WIDTH = 8
#: pixels per channel (``N H W``) below which torch's kernel is served: the wide view's
#: dozen small operations cost more there than they save (on this development machine,
#: ``benchmarks/bench_train_ops.py``: 1.08-1.48x torch's time at 6144-12288 pixels,
#: 0.38-0.74x at 24576 and more)
MIN_PIXELS = 1 << 14
#: ``False``: every map takes the module's own forward (to compare; ``benchmarks/
#: bench_train.py``'s ``trainer-torch-bn`` row)
WIDE_VIEW = True


def wide_groups(x: Tensor) -> int | None:
    """``g``, the pixels per row of the wide view of ``x``, or ``None`` when torch's own
    kernel serves ``x`` as well (see the module's text for the conditions)."""
    if x.dim() != 4 or x.device.type != "cpu" or x.dtype not in (torch.float32, torch.float64):
        return None
    if not x.is_contiguous(memory_format=torch.channels_last) or x.is_contiguous():
        return None
    N, C, H, W = x.shape
    g = VECTOR_WIDTH // math.gcd(C, VECTOR_WIDTH)
    if g == 1 or (N * H * W) % g != 0 or N * H * W < MIN_PIXELS:
        return None
    return g


def _wide(t: Tensor, g: int) -> Tensor:
    """The channels-last map ``t`` as the channels-last ``(1, g C, N H W / g, 1)`` view of
    its memory: channel ``j`` of it is channel ``j % C`` of every ``g``-th pixel."""
    N, C, H, W = t.shape
    rows = t.permute(0, 2, 3, 1).reshape(N * H * W // g, g * C)
    return rows.t().unsqueeze(0).unsqueeze(-1)


def _per_column(v: Tensor, g: int) -> Tensor:
    return v.repeat(g).view(1, -1, 1, 1)


class _WideBatchNorm(torch.autograd.Function):
    @staticmethod
    def forward(
        ctx: Any,
        x: Tensor,
        weight: Tensor,
        bias: Tensor,
        running_mean: Tensor,
        running_var: Tensor,
        factor: float,
        eps: float,
        g: int,
    ) -> Tensor:
        N, C, H, W = x.shape
        count = N * H * W
        column_mean, column_var = torch.batch_norm_update_stats(_wide(x, g), None, None, 0.0)
        column_mean, column_var = column_mean.view(g, C), column_var.view(g, C)
        mean = column_mean.mean(0)
        var = column_var.mean(0) + (column_mean - mean).square().mean(0)
        running_mean.mul_(1.0 - factor).add_(mean, alpha=factor)
        running_var.mul_(1.0 - factor).add_(var * (count / (count - 1)), alpha=factor)
        invstd = torch.rsqrt(var + eps)
        scale = weight.detach() * invstd
        shift = bias.detach() - mean * scale
        y = torch.empty_like(x, memory_format=torch.channels_last)
        torch.addcmul(_per_column(shift, g), _wide(x, g), _per_column(scale, g), out=_wide(y, g))
        ctx.save_for_backward(x, weight, mean, var)
        ctx.eps, ctx.g = eps, g
        return y

    @staticmethod
    @once_differentiable
    def backward(ctx: Any, dy: Tensor) -> tuple[Tensor | None, ...]:
        x, weight, mean, var = ctx.saved_tensors
        g, eps = ctx.g, ctx.eps
        N, C, H, W = x.shape
        count = N * H * W
        dy = dy.contiguous(memory_format=torch.channels_last)
        wide_x, wide_dy = _wide(x, g), _wide(dy, g)
        # eval mode: grad_weight = sum(dy * (x - mean) / s), grad_bias = sum(dy), per column
        _, column_dxhat, column_dy = torch.ops.aten.native_batch_norm_backward(
            wide_dy,
            wide_x,
            weight.detach().repeat(g),
            mean.repeat(g),
            var.repeat(g),
            None,
            None,
            False,
            eps,
            [False, True, True],
        )
        sum_dxhat = column_dxhat.view(g, C).sum(0)
        sum_dy = column_dy.view(g, C).sum(0)
        dx = None
        if ctx.needs_input_grad[0]:
            invstd = torch.rsqrt(var + eps)
            a = weight.detach() * invstd
            b = -a * invstd * sum_dxhat / count
            c = -a * sum_dy / count - b * mean
            dx = torch.empty_like(x, memory_format=torch.channels_last)
            wide_dx = _wide(dx, g)
            torch.addcmul(_per_column(c, g), wide_x, _per_column(b, g), out=wide_dx)
            wide_dx.addcmul_(wide_dy, _per_column(a, g))
        return (
            dx,
            sum_dxhat if ctx.needs_input_grad[1] else None,
            sum_dy if ctx.needs_input_grad[2] else None,
            None,
            None,
            None,
            None,
            None,
        )


def _served(bn: nn.Module) -> bool:
    return (
        isinstance(bn, nn.BatchNorm2d)
        and type(bn).forward is nn.BatchNorm2d.forward
        and bn.training
        and bn.track_running_stats
        and bn.affine
        and bn.running_mean is not None
        and bn.running_var is not None
        and bn.num_batches_tracked is not None
        and not torch.compiler.is_compiling()
        and not torch.jit.is_scripting()
        and not torch.jit.is_tracing()
    )


def batch_norm(x: Tensor, bn: nn.Module) -> Tensor:
    """``bn(x)``; for a training-mode :class:`torch.nn.BatchNorm2d` and a channels-last
    CPU map whose width is not a multiple of eight, computed on the wide view of the map
    (see the module's text): the same statistics, running-statistic updates, output and
    gradients up to rounding."""
    g = wide_groups(x) if WIDE_VIEW and _served(bn) else None
    if g is None:
        return cast(Tensor, bn(x))
    b = cast(nn.BatchNorm2d, bn)
    assert b.num_batches_tracked is not None
    with torch.no_grad():
        b.num_batches_tracked.add_(1)
    factor = 1.0 / float(b.num_batches_tracked) if b.momentum is None else float(b.momentum)
    out = _WideBatchNorm.apply(x, b.weight, b.bias, b.running_mean, b.running_var, factor, b.eps, g)
    return cast(Tensor, out)


__all__ = ["MIN_PIXELS", "VECTOR_WIDTH", "WIDE_VIEW", "batch_norm", "wide_groups"]
