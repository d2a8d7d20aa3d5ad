"""Geometric consistency of a reference depth map with its source views.

Convention (the MVSNet fusion scripts'): ``K`` in pixels, ``cam_from_world`` world to
camera, depth is z-depth, pixel ``(x, y)`` is column ``x``, row ``y`` at integer
coordinates. For every reference pixel ``p`` with depth ``d`` and every source ``s``:

1. ``X = d K_r^-1 [x, y, 1]`` is moved into the source and projected to ``p_s``;
2. the source depth is sampled at ``p_s`` (bilinear, OpenCV ``remap`` semantics);
3. that source point is moved back into the reference: its z is ``d_reproj`` and its
   projection ``p'``;
4. ``err_c = |p' - p|`` (pixels) and ``err_d = |d_reproj - d| / d``.

A source is consistent at level ``j`` when ``err_c < pixel[j]`` and
``err_d < relative[j]``; a pixel passes when, at some level, at least ``min_views[j]``
sources are consistent. Its fused depth is the mean of ``d`` and the ``d_reproj`` of the
sources consistent at the loosest (last) level.

Numerics follow the official numpy scripts, which is what makes their masks reproducible
to the bit: camera inverses and camera-to-camera products in float32 (numpy), their
application to pixels in float64, ``p_s``, ``d_reproj`` and ``p'`` rounded to float32
before use, ``err_c`` in float64 and ``err_d`` in float32, compared with float32
thresholds, and the fused depth summed in float32 over the sources in order. Matrices
that the official applies one after the other are composed here in float64, which
changes results only by float64 rounding (a part in 1e16). ``dtype=torch.float32`` runs
everything in float32 instead (faster, for accelerators without fast float64; masks then
differ at a few pixels in 1e5).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
from torch import Tensor

from mvskit.fusion.fused import run_chunk
from mvskit.fusion.remap import PaddedImages, RemapMode, remap_bilinear

Kernel = Literal["auto", "fused", "tensor"]

#: the fused kernel's work is split into this many chunks per worker thread (balance)
FUSED_CHUNKS_PER_WORKER = 4
#: and its chunks have at least this many pixels
FUSED_MIN_CHUNK = 4096


def uses_fused_kernel(kernel: Kernel, device: torch.device, dtype: torch.dtype) -> bool:
    """Whether ``kernel`` means the compiled loop for this device and compute dtype."""
    if kernel not in ("auto", "fused", "tensor"):
        raise ValueError(f"kernel must be 'auto', 'fused' or 'tensor', got {kernel!r}")
    applies = device.type == "cpu" and dtype == torch.float64
    if kernel == "fused" and not applies:
        raise ValueError(
            f"kernel 'fused' runs on the CPU in float64 only, got {device.type} and {dtype}"
        )
    return kernel == "fused" or (kernel == "auto" and applies)


@dataclass(frozen=True)
class ConsistencyLevels:
    """The thresholds of each consistency level, from the tightest to the loosest.

    Attributes:
        pixel: reprojection-error bounds in pixels (strict ``<``), non-decreasing.
        relative: relative depth-error bounds (strict ``<``, compared in float32),
            non-decreasing.
        min_views: how many consistent sources each level needs for a pixel to pass.
    """

    pixel: tuple[float, ...]
    relative: tuple[float, ...]
    min_views: tuple[int, ...]

    def __post_init__(self) -> None:
        n = len(self.pixel)
        if n == 0 or len(self.relative) != n or len(self.min_views) != n:
            raise ValueError(
                f"consistency levels need equally many pixel, relative and min_views "
                f"values (at least one), got {len(self.pixel)}, {len(self.relative)} "
                f"and {len(self.min_views)}"
            )
        for name, values in (("pixel", self.pixel), ("relative", self.relative)):
            if any(b < a for a, b in itertools.pairwise(values)):
                raise ValueError(
                    f"consistency levels: {name} thresholds must not decrease, got {list(values)}"
                )

    def __len__(self) -> int:
        return len(self.pixel)


@dataclass
class PairCameras:
    """A reference view's camera relations to its sources, composed in float64 from the
    float32 products the official scripts form.

    Attributes:
        to_source: :math:`(S, 3, 4)` homogeneous reference camera point to source pixel
            (``K_s [E_s E_r^-1]_{3x4}``).
        back: :math:`(S, 3, 4)` ``[d x_s, d y_s, d, 1]`` of a source pixel with depth ``d``
            to the homogeneous reference pixel (``K_r [E_r E_s^-1]_{3x4}`` after
            ``K_s^-1``); its last row is the reference camera z.
        ref_inv_K: :math:`(3, 3)`.
        world_from_ref: :math:`(3, 4)`.
    """

    to_source: Tensor
    back: Tensor
    ref_inv_K: Tensor
    world_from_ref: Tensor

    @classmethod
    def build(
        cls,
        ref_K: Tensor,
        ref_cam_from_world: Tensor,
        src_K: Tensor,
        src_cam_from_world: Tensor,
        *,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str | None = None,
    ) -> PairCameras:
        """Args: ``ref_K`` :math:`(3, 3)`, ``ref_cam_from_world`` :math:`(4, 4)`,
        ``src_K`` :math:`(S, 3, 3)`, ``src_cam_from_world`` :math:`(S, 4, 4)`."""
        f32 = lambda t: np.asarray(t.detach().cpu().numpy(), dtype=np.float32)  # noqa: E731
        Kr, Er, Ks, Es = f32(ref_K), f32(ref_cam_from_world), f32(src_K), f32(src_cam_from_world)
        for name, value, shape in (("ref K", Kr, (3, 3)), ("ref cam_from_world", Er, (4, 4))):
            if value.shape != shape:
                raise ValueError(f"{name}: expected shape {shape}, got {value.shape}")
        if Ks.ndim != 3 or Ks.shape[1:] != (3, 3) or Es.shape != (Ks.shape[0], 4, 4):
            raise ValueError(
                f"source cameras: expected K (S, 3, 3) and cam_from_world (S, 4, 4), got "
                f"{Ks.shape} and {Es.shape}"
            )
        for name, K in (("ref K", Kr), *((f"source {i} K", k) for i, k in enumerate(Ks))):
            if K[2].tolist() != [0.0, 0.0, 1.0]:
                raise ValueError(f"{name}: expected a pinhole K with last row 0 0 1, got {K[2]}")
        inv_Er = np.linalg.inv(Er)
        src_from_ref = np.stack([E @ inv_Er for E in Es])  # float32, as the official
        ref_from_src = np.stack([Er @ np.linalg.inv(E) for E in Es])
        inv_Ks = np.stack([np.linalg.inv(K) for K in Ks])
        f64 = lambda a: torch.from_numpy(np.ascontiguousarray(a, dtype=np.float64))  # noqa: E731
        to_source = f64(Ks) @ f64(src_from_ref)[:, :3, :]
        back = torch.zeros(len(Ks), 3, 4, dtype=torch.float64)
        back[:, :, :3] = f64(Kr) @ f64(ref_from_src)[:, :3, :3] @ f64(inv_Ks)
        back[:, :, 3:] = f64(Kr) @ f64(ref_from_src)[:, :3, 3:]
        put = lambda t: t.to(device=device, dtype=dtype).contiguous()  # noqa: E731
        return cls(
            to_source=put(to_source),
            back=put(back),
            ref_inv_K=put(f64(np.linalg.inv(Kr))),
            world_from_ref=put(f64(inv_Er)[:3, :]),
        )


@dataclass
class ConsistencyResult:
    """What the consistency check of one reference view gives.

    Attributes:
        geo_mask: :math:`(H, W)` bool, the pixels that pass at some level.
        depth_sum: :math:`(H, W)` float32, the sum of ``d_reproj`` over the sources
            consistent at the last level (in source order, float32).
        num_consistent: :math:`(H, W)` int64, how many sources are consistent at the last
            level.
        pass_level: :math:`(H, W)` uint8, the first level (0-based) at which the pixel
            passes, ``len(levels)`` where it passes at none.
    """

    geo_mask: Tensor
    depth_sum: Tensor
    num_consistent: Tensor
    pass_level: Tensor

    def fused_depth(self, ref_depth: Tensor, index: Tensor | None = None) -> Tensor:
        """``(ref + sum) / (1 + n)`` in float64, the official averaging rule: :math:`(H, W)`,
        or :math:`(N,)` at the flat row-major pixel ``index`` only, where given."""
        total, count, ref = self.depth_sum, self.num_consistent, ref_depth.float()
        if index is not None:
            total, count, ref = (t.reshape(-1).index_select(0, index) for t in (total, count, ref))
        return (total + ref).double() / (count + 1).double()


def check_consistency(
    ref_depth: Tensor,
    src_depths: Tensor | PaddedImages,
    cams: PairCameras,
    levels: ConsistencyLevels,
    *,
    remap: RemapMode = "opencv5",
    zero_z: float | None = 1e-5,
    chunk_pixels: int = 1 << 17,
    pixels: Tensor | None = None,
    workers: int = 1,
    kernel: Kernel = "auto",
) -> ConsistencyResult:
    """Checks reference pixels against every source at once.

    Args:
        ref_depth: :math:`(H, W)` reference depth.
        src_depths: :math:`(S, H_s, W_s)` source depths (or :class:`PaddedImages` of them).
        cams: the view's :class:`PairCameras`; their dtype (float64 or float32) is the
            compute precision.
        levels: the consistency levels.
        remap: OpenCV numerics of the bilinear sampling.
        zero_z: a reprojected homogeneous z that is exactly 0 becomes this value (ICG adds
            1e-5 there; ``None`` leaves the division by zero, as MVSTER / GeoMVSNet do).
        chunk_pixels: about how many (pixel, source) pairs are processed at once; bounds
            the working memory (roughly 200 bytes per pair in float64).
        pixels: optional :math:`(H, W)` bool, the pixels to check (default all), or
            their flat row-major indices (1-D int64, ascending); the others get
            ``geo_mask`` False and no votes. Each pixel's result does not depend on which
            others are checked.
        workers: CPU threads that process chunks side by side (each op single-threaded,
            which stays fast on a busy machine where per-op thread teams stall).
        kernel: ``"fused"`` runs each chunk as one compiled loop
            (:mod:`mvskit.fusion.fused`, CPU and float64 only), ``"tensor"`` as tensor
            operations; ``"auto"`` takes ``"fused"`` where it applies.

    Returns:
        A :class:`ConsistencyResult`.
    """
    if ref_depth.dim() != 2:
        raise ValueError(f"ref_depth: expected shape (H, W), got {tuple(ref_depth.shape)}")
    padded = src_depths if isinstance(src_depths, PaddedImages) else PaddedImages(src_depths)
    S = padded.shape[0]
    if cams.to_source.shape[0] != S:
        raise ValueError(f"{S} source depth maps but {cams.to_source.shape[0]} source cameras")
    H, W = ref_depth.shape
    device, dtype = cams.to_source.device, cams.to_source.dtype
    ref32 = ref_depth.to(device=device, dtype=torch.float32).reshape(-1)
    fused = uses_fused_kernel(kernel, device, dtype)
    counter = None if fused else _LevelCounter(levels, S, dtype, device)
    L = len(levels)
    geo = torch.zeros(H * W, dtype=torch.bool, device=device)
    dsum = torch.zeros(H * W, dtype=torch.float32, device=device)
    count = torch.zeros(H * W, dtype=torch.int64, device=device)
    passed = torch.full((H * W,), L, dtype=torch.uint8, device=device)
    if pixels is None:
        index = None
        total = H * W
    else:
        if pixels.dtype == torch.int64 and pixels.dim() == 1:
            index = pixels.to(device)
        elif tuple(pixels.shape) != (H, W) or pixels.dtype != torch.bool:
            raise ValueError(
                f"pixels: expected an {(H, W)} bool mask or 1-D int64 flat indices, got "
                f"{pixels.dtype} of shape {tuple(pixels.shape)}"
            )
        else:
            index = torch.nonzero(pixels.to(device).reshape(-1)).squeeze(1)
        total = len(index)
    step = max(1, chunk_pixels // max(1, S))
    if fused:
        # the kernel's memory does not grow with a chunk: chunks only share out the work
        step = max(FUSED_MIN_CHUNK, -(-total // (FUSED_CHUNKS_PER_WORKER * max(1, workers))))
        bounds = (
            torch.tensor(levels.pixel, dtype=dtype),
            torch.tensor(levels.relative, dtype=torch.float32),
            torch.tensor(levels.min_views, dtype=torch.int64),
        )

    def run(p0: int) -> None:
        p1 = min(total, p0 + step)
        where = torch.arange(p0, p1, device=device) if index is None else index[p0:p1]
        if fused:
            run_chunk(
                ref32, where, W, padded.shape[1:], padded.flat,
                (cams.ref_inv_K, cams.to_source, cams.back), bounds, zero_z,
                remap == "opencv4", (passed, count, dsum),
            )  # fmt: skip
            return
        d32 = ref32[where]
        x = (where % W).to(dtype)
        y = torch.div(where, W, rounding_mode="floor").to(dtype)
        err_c, err_d, d_reproj = _errors(d32, x, y, padded, cams, remap, zero_z)
        assert counter is not None
        first = counter.first_level(err_c, err_d)
        level, n_last = counter.pass_level(first)
        passed[where] = level
        geo[where] = level < L
        count[where] = n_last
        # a NaN d_reproj has a NaN err_d, so its source is consistent at no level
        masked = torch.where(first < L, d_reproj, 0.0)
        acc = masked[0].clone()
        for k in range(1, S):  # float32, in source order, as the official sum()
            acc += masked[k]
        dsum[where] = acc

    starts = range(0, total, step)
    if workers > 1 and device.type == "cpu" and len(starts) > 1:
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            with ThreadPoolExecutor(workers) as pool:
                list(pool.map(run, starts))
        finally:
            torch.set_num_threads(threads)
    else:
        for p0 in starts:
            run(p0)
    if fused:
        torch.lt(passed, L, out=geo)
    shape = (H, W)
    return ConsistencyResult(
        geo.view(shape), dsum.view(shape), count.view(shape), passed.view(shape)
    )


def _errors(
    d32: Tensor,
    x: Tensor,
    y: Tensor,
    padded: PaddedImages,
    cams: PairCameras,
    remap: RemapMode,
    zero_z: float | None,
) -> tuple[Tensor, Tensor, Tensor]:
    """``err_c`` :math:`(S, P)` (compute dtype), ``err_d`` and ``d_reproj`` (float32)."""
    dtype = cams.to_source.dtype
    S, P = cams.to_source.shape[0], d32.shape[0]
    d = d32.to(dtype)
    ref_pts = cams.ref_inv_K @ torch.stack((x * d, y * d, d))
    ref_h = torch.cat((ref_pts, torch.ones_like(d).unsqueeze(0)))  # (4, P)
    q = (cams.to_source.reshape(S * 3, 4) @ ref_h).view(S, 3, P)
    xs, ys = q[:, 0] / q[:, 2], q[:, 1] / q[:, 2]
    exact = dtype == torch.float64
    sampled = remap_bilinear(padded, xs.float(), ys.float(), remap, exact_fma=exact)
    # mixed float32 / float64 operands are promoted exactly; no separate casts
    src_h = torch.empty(S, 4, P, dtype=dtype, device=d.device)
    torch.mul(xs, sampled, out=src_h[:, 0])
    torch.mul(ys, sampled, out=src_h[:, 1])
    src_h[:, 2] = sampled
    src_h[:, 3] = 1
    proj = torch.bmm(cams.back, src_h)  # (S, 3, P): homogeneous reference pixel
    z = proj[:, 2]
    d_reproj = z.float()
    if zero_z is not None and float(z.abs().min()) == 0.0:
        z = torch.where(z == 0, torch.as_tensor(zero_z, dtype=dtype, device=z.device), z)
    dx = torch.sub((proj[:, 0] / z).float(), x)  # float32 pixel, float64 difference
    dy = torch.sub((proj[:, 1] / z).float(), y)
    err_c = dx.mul_(dx).add_(dy.mul_(dy)).sqrt_()
    err_d = (d_reproj - d32).abs_() / d32
    return err_c, err_d, d_reproj


class _Bounds:
    """Sorted bounds ``b_0 <= ... <= b_{L-1}``; counts how many are ``<= err``."""

    #: up to this many bounds are counted by comparisons (faster than bucketize)
    COMPARE_MAX = 16

    def __init__(self, bounds: Sequence[float], dtype: torch.dtype, device: torch.device) -> None:
        self.values = torch.tensor(bounds, dtype=dtype, device=device)
        self.scalars = [torch.tensor(b, dtype=dtype).item() for b in bounds]  # b in dtype
        self.L = len(bounds)
        self.scale: float | None = None
        self.offset = 0
        # bounds i * base for consecutive i and a power-of-two base: err / base is exact, so
        # the count is a floor (the official pixel bounds 1/2, 1/4, 1/8 per level are)
        step = bounds[1] - bounds[0] if self.L > 1 else 0.0
        if step > 0 and math.frexp(step)[0] == 0.5 and float(bounds[0] / step).is_integer():
            first = int(bounds[0] / step)
            if first >= 1 and all(b == (first + j) * step for j, b in enumerate(bounds)):
                self.scale, self.offset = 1.0 / step, first - 1

    def count_below(self, err: Tensor) -> Tensor:
        """:math:`(S, P)` uint8; NaN counts as above every bound."""
        if self.L == 1:
            return (~(err < self.values[0])).to(torch.uint8)
        if self.scale is not None:
            steps = torch.mul(err, self.scale).nan_to_num_(nan=math.inf).floor_()
            return steps.sub_(self.offset).clamp_(0, self.L).to(torch.uint8)
        if self.L <= self.COMPARE_MAX:
            # the values are rounded to err's dtype already, so each test is the same
            # comparison the official makes
            e = torch.nan_to_num(err, nan=math.inf)
            count = torch.zeros(err.shape, dtype=torch.uint8, device=err.device)
            hit = torch.empty(err.shape, dtype=torch.bool, device=err.device)
            for b in self.scalars:
                torch.ge(e, b, out=hit)
                count += hit.view(torch.uint8)
            return count
        return torch.bucketize(err, self.values, right=True).to(torch.uint8)


class _LevelCounter:
    """Per-source tightest levels and per-pixel votes, vectorised over sources.

    Votes are counted in one int64 per pixel ("SIMD within a register"): a source whose
    tightest level is ``l`` adds ``1 << (5 l)``, so five-bit field ``l`` of the sum counts
    the sources with tightest level ``l``. Shifted self-additions turn the fields into
    running sums (field ``j``: the sources consistent at level ``j``); adding
    ``16 - need_j`` to field ``j`` sets its top bit exactly when the level passes, and
    the lowest such bit is the first passing level. Exact while there are at most 15
    sources and 11 levels (no field overflows); beyond that a scatter-add histogram is
    used.
    """

    _BITS = 5

    def __init__(
        self, levels: ConsistencyLevels, S: int, dtype: torch.dtype, device: torch.device
    ) -> None:
        self.L = len(levels)
        self.pix = _Bounds(levels.pixel, dtype, device)
        self.rel = _Bounds(levels.relative, torch.float32, device)
        # N_j >= need_j; a level needing more than S sources can never pass
        need = [n if n <= S else S + 1 for n in levels.min_views]
        self.need = torch.tensor(need, dtype=torch.int64, device=device).unsqueeze(1)
        b = self._BITS
        self.packed = S <= 15 and self.L <= 11 and all(n >= 1 for n in need)
        # need_j > 16 only where it exceeds S (impossible): add 0, the top bit stays clear
        self.bias = sum(max(0, 16 - n) << (b * j) for j, n in enumerate(need))
        self.guards = sum(16 << (b * j) for j in range(self.L))

    def first_level(self, err_c: Tensor, err_d: Tensor) -> Tensor:
        """:math:`(S, P)` uint8: the tightest level each source passes (L: none).

        The thresholds are sorted, so level ``j`` holds iff ``j >= #(bounds <= error)``
        (NaN errors count as above every bound)."""
        return torch.maximum(self.pix.count_below(err_c), self.rel.count_below(err_d))

    def pass_level(self, first: Tensor) -> tuple[Tensor, Tensor]:
        """The first passing level per pixel (uint8, L: none) and the number of sources
        consistent at the last level."""
        if not self.packed:
            return self._pass_level_histogram(first)
        b, L = self._BITS, self.L
        one = torch.ones((), dtype=torch.int64, device=first.device)
        fields = torch.bitwise_left_shift(one, first.to(torch.int64).mul_(b)).sum(0)
        for k in (1, 2, 4, 8):  # running sums over the (at most 12) fields, in 60 bits
            shift = b * k
            low = fields & ((1 << (60 - shift)) - 1)  # what stays below bit 60: no overflow
            fields += torch.bitwise_left_shift(low, shift)
        votes_last = torch.bitwise_right_shift(fields, b * (L - 1)).bitwise_and_(31)
        passing = fields.add_(self.bias).bitwise_and_(self.guards)
        lowest = passing & -passing
        # lowest = 2 ** (5 j + 4) for the first passing level j; frexp gives 5 j + 5
        exponent = torch.frexp(lowest.double()).exponent
        level = torch.where(passing == 0, L, torch.div(exponent - b, b, rounding_mode="floor"))
        return level.to(torch.uint8), votes_last

    def _pass_level_histogram(self, first: Tensor) -> tuple[Tensor, Tensor]:
        P = first.shape[1]
        hist = torch.zeros(self.L + 1, P, dtype=torch.int64, device=first.device)
        idx = first.to(torch.int64)
        hist.scatter_add_(0, idx, torch.ones_like(idx))
        votes = hist[: self.L].cumsum(0)  # (L, P): sources consistent at level <= j
        ok = votes >= self.need
        # the first passing level = the number of levels before the first pass
        level = (ok.cumsum(0) == 0).sum(0).to(torch.uint8)
        return level, votes[-1]
