"""Bilinear x2 upsampling (``align_corners=True``) with a separable backward.

The forward is ``F.interpolate(x, scale_factor=2.0, mode="bilinear", align_corners=True)``,
the same values bit for bit. Its gradient is the transposed interpolation, which torch
computes by scattering every output pixel into its four sources one at a time. Along one
axis, the transposed interpolation from ``2n`` samples to ``n`` reads, for source ``i``,
the even samples ``2i`` and ``2i + 2`` and the odd samples ``2i + 1`` and ``2i - 1``
(align_corners puts output ``j`` at source position ``j (n - 1) / (2n - 1)``): four
products with per-index weights. :func:`upsample2x` applies that along the rows, on the
even and odd rows of the gradient as strided views, then along the columns, on the
half-size result split into its even and odd columns: eight vectorised multiply-adds and
one half-size copy, 0.40-0.48x the time of torch's backward here. On CPU the same sums
are a compiled loop (numba) that forms one source row at a time in a buffer that stays in
cache and transposes its columns there, one pass over the gradient (forward plus
backward 0.30-0.61x torch's time on the pyramid's sizes, against 0.50-0.76x with the
tensor operations; ``benchmarks/bench_train_ops.py``). The weights are read
off torch's own 1-D interpolation of a basis at the gradient's type, so they are the
forward's; the gradient differs from torch's only in the order of its sums (relative
differences about 1e-7). Half-type gradients take torch's backward.
"""

from __future__ import annotations

import functools
from typing import Any, cast

import torch
import torch.nn.functional as F
from torch import Tensor

from mvskit.utils.threads import split_range


@functools.lru_cache(maxsize=64)
def _taps(n: int, dtype: torch.dtype, device: torch.device) -> tuple[Tensor, ...]:
    """Weights ``(a, b, c, d)`` of ``grad[i] = a E[i] + b E[i + 1] + c O[i] + d O[i - 1]``
    (``E``, ``O``: the even and odd samples) for ``2n -> n``."""
    # A[j, i]: the weight of source i in output j, from torch's own interpolation at the
    # gradient's type (torch computes the source positions at that type)
    basis = torch.eye(n, dtype=dtype).view(1, n, n)
    A = F.interpolate(basis, size=2 * n, mode="linear", align_corners=True)[0].t()
    i = torch.arange(n)
    a, c = A[2 * i, i], A[2 * i + 1, i]
    b, d = torch.zeros(n, dtype=A.dtype), torch.zeros(n, dtype=A.dtype)
    b[:-1] = A[2 * i[:-1] + 2, i[:-1]]
    d[1:] = A[2 * i[1:] - 1, i[1:]]
    covered = torch.zeros_like(A, dtype=torch.bool)
    covered[2 * i, i] = covered[2 * i + 1, i] = True
    covered[2 * i[:-1] + 2, i[:-1]] = covered[2 * i[1:] - 1, i[1:]] = True
    if bool(((A != 0) & ~covered).any()):  # never for align_corners=True x2
        raise AssertionError(f"x2 interpolation of {n} samples reads outside its four taps")
    return tuple(v.to(device=device) for v in (a, b, c, d))


def _transpose_along(even: Tensor, odd: Tensor, taps: tuple[Tensor, ...], dim: int) -> Tensor:
    """``a E[i] + b E[i + 1] + c O[i] + d O[i - 1]`` along ``dim`` (-1 or -2)."""
    shape = (-1,) if dim == -1 else (-1, 1)
    a, b, c, d = (t.view(shape) for t in taps)
    n = even.shape[dim]
    out = even * a
    out.addcmul_(odd, c)
    if n > 1:
        out.narrow(dim, 0, n - 1).addcmul_(even.narrow(dim, 1, n - 1), b.narrow(0, 0, n - 1))
        out.narrow(dim, 1, n - 1).addcmul_(odd.narrow(dim, 0, n - 1), d.narrow(0, 1, n - 1))
    return out


def upsample2x_backward(grad: Tensor) -> Tensor:
    """The gradient of :func:`upsample2x`'s input from that of its output
    :math:`(N, C, 2h, 2w)`: :math:`(N, C, h, w)`."""
    grad = grad.contiguous()
    N, C, H2, W2 = grad.shape
    h, w = H2 // 2, W2 // 2
    if grad.dtype not in (torch.float32, torch.float64):
        # half types: torch's own backward, which accumulates at float32
        return torch.ops.aten.upsample_bilinear2d_backward(
            grad, [H2, W2], [N, C, h, w], True, 2.0, 2.0
        )
    if grad.device.type == "cpu" and COMPILED_BACKWARD:
        from mvskit.nn import _upsample_kernel  # lazy: numba, where a backward runs

        out = grad.new_empty(N, C, h, w)
        args = (
            grad.detach().view(N * C, H2, W2).numpy(),
            *(t.numpy() for t in _taps(h, grad.dtype, grad.device)),
            *(t.numpy() for t in _taps(w, grad.dtype, grad.device)),
            out.view(N * C, h, w).numpy(),
        )
        split_range(lambda m0, m1: _upsample_kernel.transpose_x2(*args, m0, m1), N * C)
        return out
    rows = grad.view(N, C, h, 2, W2)
    half = _transpose_along(
        rows[:, :, :, 0], rows[:, :, :, 1], _taps(h, grad.dtype, grad.device), dim=-2
    )
    cols = half.view(N, C, h, w, 2).permute(4, 0, 1, 2, 3).contiguous()  # (2, N, C, h, w)
    return _transpose_along(cols[0], cols[1], _taps(w, grad.dtype, grad.device), dim=-1)


#: whether :func:`upsample2x_backward` runs the compiled loop on CPU
#: (``mvskit.nn._upsample_kernel``); ``False``: the separable tensor operations, which
#: also serve other devices
COMPILED_BACKWARD = True


class _Upsample2x(torch.autograd.Function):
    @staticmethod
    def forward(ctx: Any, x: Tensor) -> Tensor:
        return F.interpolate(x, scale_factor=2.0, mode="bilinear", align_corners=True)

    @staticmethod
    def backward(ctx: Any, grad: Tensor) -> Tensor:
        return upsample2x_backward(grad)


def upsample2x(x: Tensor) -> Tensor:
    """Bilinear x2 upsampling of :math:`(N, C, h, w)` maps with ``align_corners=True``:
    ``F.interpolate``'s values, and under autograd the separable backward above."""
    if x.dim() != 4:
        raise ValueError(f"upsample2x needs (N, C, h, w) maps, got shape {tuple(x.shape)}")
    if torch.is_grad_enabled() and x.requires_grad:
        return cast(Tensor, _Upsample2x.apply(x))
    return F.interpolate(x, scale_factor=2.0, mode="bilinear", align_corners=True)


__all__ = ["upsample2x", "upsample2x_backward"]
