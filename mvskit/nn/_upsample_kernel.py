"""The compiled loop of :func:`mvskit.nn.upsample.upsample2x_backward` (imports numba).

The function here is numba-compiled, so mypy, which cannot follow numba's decorators,
does not check this module.
"""

# mypy: ignore-errors

from __future__ import annotations

import numba
import numpy as np

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}


@numba.njit(**_JIT)
def transpose_x2(grad, ra, rb, rc, rd, ca, cb, cc, cd, out, m0, m1):
    """``out[m]``, :math:`(h, w)`, the transposed x2 interpolation of ``grad[m]``,
    :math:`(2h, 2w)`, for ``m0 <= m < m1``. Along the rows, source row ``i`` is
    ``a E[i] + c O[i] + b E[i + 1] + d O[i - 1]`` (``E``, ``O``: the even and odd rows;
    ``ra .. rd`` the row taps), formed one row at a time in a buffer that stays in cache;
    then the same along that row's columns with the column taps ``ca .. cd``. One pass
    over ``grad``."""
    h = out.shape[1]
    w = out.shape[2]
    W2 = grad.shape[2]
    row = np.empty(W2, grad.dtype)
    for m in range(m0, m1):
        for i in range(h):
            a = ra[i]
            c = rc[i]
            even = grad[m, 2 * i]
            odd = grad[m, 2 * i + 1]
            for x in range(W2):
                row[x] = even[x] * a + odd[x] * c
            if i + 1 < h:
                b = rb[i]
                below = grad[m, 2 * i + 2]
                for x in range(W2):
                    row[x] += below[x] * b
            if i > 0:
                d = rd[i]
                above = grad[m, 2 * i - 1]
                for x in range(W2):
                    row[x] += above[x] * d
            dst = out[m, i]
            for j in range(w):
                v = row[2 * j] * ca[j] + row[2 * j + 1] * cc[j]
                if j + 1 < w:
                    v += row[2 * j + 2] * cb[j]
                if j > 0:
                    v += row[2 * j - 1] * cd[j]
                dst[j] = v
