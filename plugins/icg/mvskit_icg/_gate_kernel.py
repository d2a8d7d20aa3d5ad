"""The compiled loops of :func:`mvskit_icg.ivf_fpn.gated_sum` (imports numba).

Maps are :math:`(M, H, W)` (``M = N C``, one row-gate vector :math:`(M, H)` and one
column-gate vector :math:`(M, W)` per map); each function works on the maps
``m0 <= m < m1``, so that threads can take disjoint ranges. The functions are
numba-compiled, so mypy, which cannot follow numba's decorators, does not check this
module.
"""

# mypy: ignore-errors

from __future__ import annotations

import numba

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}


@numba.njit(**_JIT)
def gated_sum_forward(top, x, a_h, a_w, out, m0, m1):
    """``out = x * a_w * a_h + top``, element by element in that order (the values of
    ``torch.mul(x, a_w).mul_(a_h).add_(top)``), in one pass."""
    H = x.shape[1]
    W = x.shape[2]
    for m in range(m0, m1):
        for h in range(H):
            a = a_h[m, h]
            for w in range(W):
                out[m, h, w] = x[m, h, w] * a_w[m, w] * a + top[m, h, w]


@numba.njit(**_JIT)
def gated_sum_backward(grad, x, a_h, a_w, g_x, g_h, g_w, m0, m1):
    """In one pass over ``grad`` and ``x``: ``g_x = grad * a_w * a_h`` (that order), the
    row gates' gradient ``g_h[m, h] = sum_w grad x a_w`` and the column gates'
    ``g_w[m, w] = sum_h a_h grad x``, with ``t = grad * x`` formed once per element."""
    H = x.shape[1]
    W = x.shape[2]
    for m in range(m0, m1):
        for w in range(W):
            g_w[m, w] = 0
        for h in range(H):
            a = a_h[m, h]
            s = g_h.dtype.type(0)
            for w in range(W):
                gv = grad[m, h, w]
                t = gv * x[m, h, w]
                s += t * a_w[m, w]
                g_w[m, w] += a * t
                g_x[m, h, w] = gv * a_w[m, w] * a
            g_h[m, h] = s
