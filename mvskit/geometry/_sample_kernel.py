"""The compiled loop of :func:`mvskit.geometry.warping.sample_grad_input` (imports numba).

The function here is numba-compiled, so mypy, which cannot follow numba's decorators,
does not check this module.
"""

# mypy: ignore-errors

from __future__ import annotations

import numba
import numpy as np

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}

#: output samples whose corners and weights are worked out at once (they stay in L1)
BLOCK = 256
_NONE, _FULL, _PART = 0, 1, 2


@numba.njit(**_JIT)
def scatter_grad_input(grad, grid, out, n0, n1):
    """``out[n] +=`` the transposed bilinear sampling of ``grad[n]``, for ``n0 <= n < n1``.

    ``grad`` :math:`(N, C, P)` is the gradient of ``grid_sample``'s output (its ``P``
    output samples flattened), ``grid`` :math:`(N, P, 2)` its normalised ``(x, y)``
    (``align_corners=True``), ``out`` :math:`(N, C, H, W)` the input gradient, zeros on
    entry. Corners outside the map (zero padding) and non-finite grid points take
    nothing. Positions and weights are torch's, at the grid's type: ``ix = (x + 1) / 2
    (W - 1)``, ``x0 = floor(ix)``, and the north-west corner's weight is
    ``(x0 + 1 - ix) (y0 + 1 - iy)``, and so on.
    """
    _, C, P = grad.shape
    H = out.shape[2]
    W = out.shape[3]
    # float32 constants: a float32 grid stays at float32 (torch's arithmetic), a float64
    # one at float64
    one = np.float32(1.0)
    two = np.float32(2.0)
    wm1 = np.float32(W - 1)
    hm1 = np.float32(H - 1)
    kind = np.empty(BLOCK, np.int8)
    base = np.empty(BLOCK, np.int64)
    cx = np.empty(BLOCK, np.int64)
    cy = np.empty(BLOCK, np.int64)
    wt = np.empty((BLOCK, 4), out.dtype)
    for n in range(n0, n1):
        plane = out[n].reshape(C, H * W)
        for p0 in range(0, P, BLOCK):
            m = min(BLOCK, P - p0)
            for j in range(m):
                ix = (grid[n, p0 + j, 0] + one) / two * wm1
                iy = (grid[n, p0 + j, 1] + one) / two * hm1
                # no corner inside the map, or no position at all (NaN compares false)
                if not (ix > -one and iy > -one and ix < W and iy < H):
                    kind[j] = _NONE
                    continue
                x0 = np.floor(ix)
                y0 = np.floor(iy)
                wt[j, 0] = (x0 + one - ix) * (y0 + one - iy)
                wt[j, 1] = (ix - x0) * (y0 + one - iy)
                wt[j, 2] = (x0 + one - ix) * (iy - y0)
                wt[j, 3] = (ix - x0) * (iy - y0)
                xi = np.int64(x0)
                yi = np.int64(y0)
                base[j] = yi * W + xi
                cx[j] = xi
                cy[j] = yi
                inside = xi >= 0 and yi >= 0 and xi + 1 < W and yi + 1 < H
                kind[j] = _FULL if inside else _PART
            for c in range(C):
                dst = plane[c]
                for j in range(m):
                    k = kind[j]
                    if k == _NONE:
                        continue
                    v = grad[n, c, p0 + j]
                    b = base[j]
                    if k == _FULL:
                        dst[b] += wt[j, 0] * v
                        dst[b + 1] += wt[j, 1] * v
                        dst[b + W] += wt[j, 2] * v
                        dst[b + W + 1] += wt[j, 3] * v
                        continue
                    xi = cx[j]
                    yi = cy[j]
                    if yi >= 0:
                        if xi >= 0:
                            dst[b] += wt[j, 0] * v
                        if xi + 1 < W:
                            dst[b + 1] += wt[j, 1] * v
                    if yi + 1 < H:
                        if xi >= 0:
                            dst[b + W] += wt[j, 2] * v
                        if xi + 1 < W:
                            dst[b + W + 1] += wt[j, 3] * v
