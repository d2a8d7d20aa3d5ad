"""The compiled loop of :mod:`mvskit.fusion.fused` (imports numba; import it lazily).

Its numerics are documented there; the functions here are numba-compiled, so mypy, which
cannot follow numba's decorators, does not check this module.
"""

# mypy: ignore-errors

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
from numba import types
from numba.extending import intrinsic

from mvskit.fusion.remap import _PAD, _TAB

#: pixels per block of the kernel's loops
BLOCK = 256


@intrinsic
def fma32(typingctx: Any, a: Any, b: Any, c: Any) -> Any:
    """``a * b + c`` in float32, rounded once (``llvm.fma``)."""
    sig = types.float32(types.float32, types.float32, types.float32)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.fma(*args)

    return sig, codegen


f32 = np.float32
f64 = np.float64

# the helpers are inlined by numba (as calls, each sample would pass the array and count
# references to it, which took half the loop's time)
_INLINE = {"cache": True, "nogil": True, "error_model": "numpy", "inline": "always"}


@numba.njit(**_INLINE)
def linear(M: Any, a: float, b: float, c: float) -> tuple[float, float, float]:
    """``M @ (a, b, c)`` for a :math:`(3, 3)` ``M``, each row summed left to right."""
    return (
        M[0, 0] * a + M[0, 1] * b + M[0, 2] * c,
        M[1, 0] * a + M[1, 1] * b + M[1, 2] * c,
        M[2, 0] * a + M[2, 1] * b + M[2, 2] * c,
    )


@numba.njit(**_INLINE)
def affine(M: Any, a: float, b: float, c: float) -> tuple[float, float, float]:
    """``M @ (a, b, c, 1)`` for a :math:`(3, 4)` ``M``, each row summed left to right."""
    return (
        M[0, 0] * a + M[0, 1] * b + M[0, 2] * c + M[0, 3],
        M[1, 0] * a + M[1, 1] * b + M[1, 2] * c + M[1, 3],
        M[2, 0] * a + M[2, 1] * b + M[2, 2] * c + M[2, 3],
    )


@numba.njit(**_INLINE)
def clamped(v: Any, size: int) -> Any:
    """``_finite_clamped``'s effect: into ``[-8, size + 8]``, NaN to -8 (the comparisons
    fail for it); ``+inf`` goes to ``size + 8`` rather than -8, which samples the same 0."""
    low = f32(-8.0)
    high = f32(size + 8)
    v = v if v > low else low
    return v if v < high else high


@numba.njit(**_INLINE)
def position(xf: Any, yf: Any, stride: int, H: int, W: int, v4: bool) -> Any:
    """The top-left tap's flat index in the framed image and the two fractions."""
    xf = clamped(xf, W)
    yf = clamped(yf, H)
    if not v4:
        x0 = np.floor(xf)
        y0 = np.floor(yf)
        fx = f32(xf - x0)
        fy = f32(yf - y0)
    else:
        tab = f32(_TAB)
        qx = np.rint(f32(xf * tab))
        qy = np.rint(f32(yf * tab))
        x0 = np.floor(f32(qx / tab))
        y0 = np.floor(f32(qy / tab))
        fx = f32(f32(qx - f32(x0 * tab)) / tab)
        fy = f32(f32(qy - f32(y0 * tab)) / tab)
    lo = f32(-2.0)
    x0 = x0 if x0 > lo else lo
    y0 = y0 if y0 > lo else lo
    x0 = x0 if x0 < f32(W) else f32(W)
    y0 = y0 if y0 < f32(H) else f32(H)
    return (np.int64(y0) + _PAD) * stride + np.int64(x0) + _PAD, fx, fy


@numba.njit(**_INLINE)
def blend(image: Any, base: int, stride: int, fx: Any, fy: Any, v4: bool) -> Any:
    """The bilinear sample from the four taps at ``base``."""
    v00 = image[base]
    v01 = image[base + 1]
    v10 = image[base + stride]
    v11 = image[base + stride + 1]
    if not v4:
        t0 = fma32(fx, f32(v01 - v00), v00)
        t1 = fma32(fx, f32(v11 - v10), v10)
        return fma32(fy, f32(t1 - t0), t0)
    one = f32(1.0)
    w00 = f32(f32(one - fy) * f32(one - fx))
    w01 = f32(f32(one - fy) * fx)
    w10 = f32(fy * f32(one - fx))
    w11 = f32(fy * fx)
    acc = f32(v00 * w00)
    acc = f32(acc + f32(v01 * w01))
    acc = f32(acc + f32(v10 * w10))
    return f32(acc + f32(v11 * w11))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def consistency(
    ref: Any,  # (H*W,) float32 reference depth
    pixels: Any,  # (P,) int64 flat row-major indices to check
    W: int,
    H_src: int,
    W_src: int,
    inv_K: Any,  # (3, 3) float64
    to_source: Any,  # (S, 3, 4) float64
    back: Any,  # (S, 3, 4) float64
    flat: Any,  # (S, (H_src + 4) * (W_src + 4)) float32, framed by zeros
    pix_bounds: Any,  # (L,) float64
    rel_bounds: Any,  # (L,) float32
    need: Any,  # (L,) int64
    zero_z: float,
    has_zero_z: bool,
    v4: bool,
    out_level: Any,  # (H*W,) uint8, written at the pixels only
    out_count: Any,  # (H*W,) int64
    out_sum: Any,  # (H*W,) float32
) -> None:
    """The check of :func:`mvskit.fusion.fused.run_chunk` (which documents the arguments)."""
    S = to_source.shape[0]
    L = pix_bounds.shape[0]
    stride = W_src + 2 * _PAD
    n = BLOCK
    # one block of pixels at a time, each step a simple loop over the block that LLVM
    # vectorises; the block's arrays stay in the cache
    d32 = np.empty(n, dtype=np.float32)
    x = np.empty(n)
    y = np.empty(n)
    r0 = np.empty(n)
    r1 = np.empty(n)
    r2 = np.empty(n)
    xs = np.empty(n)
    ys = np.empty(n)
    v = np.empty(n, dtype=np.float32)
    err_c = np.empty(n)
    err_d = np.empty(n, dtype=np.float32)
    d_reproj = np.empty(n, dtype=np.float32)
    first = np.empty(n, dtype=np.int64)
    rel = np.empty(n, dtype=np.int64)
    votes = np.empty((L, n), dtype=np.int64)  # votes[j]: sources consistent at level j
    acc = np.empty(n, dtype=np.float32)
    tap = np.empty(n, dtype=np.int64)
    fx = np.empty(n, dtype=np.float32)
    fy = np.empty(n, dtype=np.float32)
    for start in range(0, pixels.shape[0], n):
        m = min(n, pixels.shape[0] - start)
        for i in range(m):
            k = pixels[start + i]
            d32[i] = ref[k]
            x[i] = f64(k % W)
            y[i] = f64(k // W)
        for i in range(m):
            d = f64(d32[i])
            r0[i], r1[i], r2[i] = linear(inv_K, x[i] * d, y[i] * d, d)
        votes[:, :m] = 0
        for s in range(S):
            T = to_source[s]
            for i in range(m):
                q0, q1, q2 = affine(T, r0[i], r1[i], r2[i])
                xs[i] = q0 / q2
                ys[i] = q1 / q2
            for i in range(m):
                tap[i], fx[i], fy[i] = position(f32(xs[i]), f32(ys[i]), stride, H_src, W_src, v4)
            image = flat[s]
            for i in range(m):
                v[i] = blend(image, tap[i], stride, fx[i], fy[i], v4)
            B = back[s]
            for i in range(m):
                h2 = f64(v[i])
                p0, p1, z = affine(B, xs[i] * h2, ys[i] * h2, h2)
                dr = f32(z)
                d_reproj[i] = dr
                z = zero_z if (has_zero_z and z == 0.0) else z
                dx = f64(f32(p0 / z)) - x[i]
                dy = f64(f32(p1 / z)) - y[i]
                ec = math.sqrt(dx * dx + dy * dy)
                ed = f32(f32(abs(f32(dr - d32[i]))) / d32[i])
                # NaN counts as above every bound
                err_c[i] = ec if ec == ec else math.inf
                err_d[i] = ed if ed == ed else f32(math.inf)
                first[i] = 0
                rel[i] = 0
            # the tightest level: how many bounds are <= the error
            for j in range(L):
                bc = pix_bounds[j]
                bd = rel_bounds[j]
                for i in range(m):
                    first[i] += np.int64(err_c[i] >= bc)
                    rel[i] += np.int64(err_d[i] >= bd)
            for i in range(m):
                f = max(first[i], rel[i])
                first[i] = f
                masked = d_reproj[i] if f < L else f32(0.0)
                acc[i] = masked if s == 0 else f32(acc[i] + masked)
            for j in range(L):
                for i in range(m):
                    votes[j, i] += np.int64(first[i] <= j)
        for i in range(m):
            level = L
            for j in range(L - 1, -1, -1):
                if votes[j, i] >= need[j]:
                    level = j
            k = pixels[start + i]
            out_level[k] = level
            out_count[k] = votes[L - 1, i]
            out_sum[k] = acc[i]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def points(
    pixels: Any,  # (P,) int64 flat row-major indices, ascending
    W: int,
    level: Any,  # (H*W,) uint8 first passing level
    L: int,
    total: Any,  # (H*W,) float32 depth sums
    count: Any,  # (H*W,) int64 consistent sources
    depth: Any,  # (H*W,) float32 reference depth
    keep: Any,  # (H*W,) bool: the raw depth replaces the fused one
    inv_K: Any,  # (3, 3) float64
    world_from_ref: Any,  # (3, 4) float64
    image: Any,  # (H*W, 3) uint8
    xyz: Any,  # (P, 3) float32 out
    rgb: Any,  # (P, 3) uint8 out
) -> int:
    """The points of :func:`mvskit.fusion.fused.fused_points` (which documents the
    arguments); returns how many were written."""
    n = 0
    for p in range(pixels.shape[0]):
        k = pixels[p]
        if level[k] >= L:
            continue
        d = f64(depth[k]) if keep[k] else f64(f32(total[k] + depth[k])) / f64(count[k] + 1)
        c0, c1, c2 = linear(inv_K, f64(k % W) * d, f64(k // W) * d, d)
        world = affine(world_from_ref, c0, c1, c2)
        for r in range(3):
            xyz[n, r] = f32(world[r])
            rgb[n, r] = image[k, r]
        n += 1
    return n
