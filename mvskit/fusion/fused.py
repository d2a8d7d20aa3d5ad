"""The consistency check of :mod:`mvskit.fusion.consistency` as one compiled loop (numba).

:func:`mvskit.fusion.consistency.check_consistency` evaluates its formulas as tensor
operations, each a pass over every (pixel, source) pair: about ninety passes, each
reading and writing memory. Here the same formulas run per pixel and per source in one
loop compiled by numba, with the same numerics (see that module's notes):

- float64 where the tensor path uses float64, float32 where it rounds to float32, the
  same operations in the same order; every product and sum rounds separately (numba
  fuses nothing without ``fastmath``);
- OpenCV 5's fused multiply-adds as true single-rounding FMAs (LLVM's ``llvm.fma``),
  OpenCV 4's 1/32-pixel weights as :func:`mvskit.fusion.remap.remap_bilinear` forms them;
- the threshold tests as comparisons in the thresholds' dtype.

The one freedom is in the 3x3 and 3x4 matrix products, which the tensor path leaves to
the BLAS: here they are summed left to right. Where a BLAS sums in another order or with
fused multiply-adds, values could move by float64 rounding (a part in 1e16), the order of
difference the tensor path already has from the official scripts, which apply the camera
matrices one after the other. With the BLAS of torch's CPU build the two paths agree to
the bit, which ``tests/fusion/test_fused_kernel.py`` requires of every output.

The loop releases the GIL, so chunks of pixels run side by side on threads. Compiled
code is cached next to this module (numba's ``cache=True``), so only the first call on a
machine compiles (a few seconds).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor


def run_chunk(
    ref32: Tensor,
    where: Tensor,
    W: int,
    src_shape: tuple[int, int],
    flat: Tensor,
    cams: tuple[Tensor, Tensor, Tensor],
    bounds: tuple[Tensor, Tensor, Tensor],
    zero_z: float | None,
    v4: bool,
    out: tuple[Tensor, Tensor, Tensor],
) -> None:
    """Checks the reference pixels at the flat row-major indices ``where`` (int64).

    ``cams`` are the reference's inverse ``K`` and the ``to_source`` and ``back`` products
    of :class:`~mvskit.fusion.consistency.PairCameras` (float64); ``bounds`` the float64
    pixel bounds, float32 relative bounds and int64 ``min_views`` of the levels. Into
    ``out``, three flat CPU tensors of the reference's size, it writes at those pixels
    their first passing level (uint8), the number of sources consistent at the last level
    (int64) and the float32 sum of those sources' ``d_reproj``.
    """
    np_ = lambda t: t.detach().numpy()  # noqa: E731
    _compiled().consistency(
        np_(ref32),
        np_(where),
        W,
        src_shape[0],
        src_shape[1],
        *(np_(t) for t in cams),
        np_(flat),
        *(np_(t) for t in bounds),
        0.0 if zero_z is None else float(zero_z),
        zero_z is not None,
        v4,
        *(np_(t) for t in out),
    )


def fused_points(
    pixels: Tensor,
    W: int,
    level: Tensor,
    L: int,
    total: Tensor,
    count: Tensor,
    depth: Tensor,
    keep: Tensor | None,
    inv_K: Tensor,
    world_from_ref: Tensor,
    image: Tensor,
) -> tuple[Tensor, Tensor]:
    """The points of the checked pixels that passed, in one loop.

    Of the flat row-major ``pixels`` (int64, ascending), those whose ``level`` is below
    ``L`` get the fused depth ``(total + depth) / (count + 1)`` (the sum in float32, the
    division in float64, as :meth:`ConsistencyResult.fused_depth`), or their raw ``depth``
    where ``keep``, and are back-projected with the float64 ``inv_K`` and
    ``world_from_ref`` :math:`(3, 4)` as :func:`mvskit.fusion.base._points` does. Returns
    the :math:`(N, 3)` float32 positions and uint8 colours of ``image`` :math:`(H, W, 3)`,
    in pixel order. ``level``, ``total``, ``count``, ``depth`` and ``keep`` are
    :math:`(H, W)` CPU tensors.
    """
    P = pixels.shape[0]
    xyz = torch.empty(P, 3, dtype=torch.float32)
    rgb = torch.empty(P, 3, dtype=torch.uint8)
    flat = lambda t: t.detach().reshape(-1).contiguous().numpy()  # noqa: E731
    keep = torch.zeros_like(level, dtype=torch.bool) if keep is None else keep
    n = _compiled().points(
        pixels.contiguous().numpy(),
        W,
        flat(level),
        L,
        flat(total),
        flat(count),
        flat(depth.float()),
        flat(keep.bool()),
        inv_K.contiguous().numpy(),
        world_from_ref.contiguous().numpy(),
        image.detach().reshape(-1, 3).contiguous().numpy(),
        xyz.numpy(),
        rgb.numpy(),
    )
    return xyz[:n], rgb[:n]


def _compiled() -> Any:
    """The compiled module (numba is imported on first use)."""
    from mvskit.fusion import _fused_kernel  # lazy: numba, where a loop runs

    return _fused_kernel
