"""Convolution blocks.

Cost volumes inside regularizers are kept in the *plane-major* layout
:math:`(B D, C, h, w)`: every depth plane is an image of the batch, so kernels of depth 1
run as plain 2-D convolutions (oneDNN's fast path) and a 3x3x3 kernel runs as one 2-D
convolution producing the three depth taps at once, followed by two shifted additions.
Weights are stored with the 3-D shapes of :class:`torch.nn.Conv3d` /
:class:`torch.nn.ConvTranspose3d`, so checkpoints of 3-D implementations load unchanged.
BatchNorm over the plane-major layout is :class:`torch.nn.BatchNorm2d`, whose statistics
(over B, D, h, w) equal those of ``BatchNorm3d`` over :math:`(B, C, D, h, w)`; in training,
at widths that are not a multiple of eight, it runs on a wider view of the channels-last
memory (:func:`mvskit.nn.batchnorm.batch_norm`).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any, ClassVar, cast

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.autograd.function import once_differentiable

from mvskit.nn import bands
from mvskit.nn.bands import row_bands
from mvskit.nn.batchnorm import batch_norm


def to_plane_major(volume: Tensor) -> Tensor:
    """:math:`(B, C, D, h, w)` -> :math:`(B D, C, h, w)`, in channels-last memory order
    (on CPU, oneDNN's convolutions run about twice as fast on it at these widths)."""
    B, C, D, H, W = volume.shape
    # (contiguous: with B = 1 the reshape is a view that keeps the volume's own strides)
    planes = volume.permute(0, 2, 3, 4, 1).reshape(B * D, H, W, C).contiguous()
    return planes.permute(0, 3, 1, 2)


def from_plane_major(planes: Tensor, depth: int) -> Tensor:
    """:math:`(B D, C, h, w)` -> :math:`(B, C, D, h, w)`."""
    BD, C, H, W = planes.shape
    return planes.reshape(BD // depth, depth, C, H, W).permute(0, 2, 1, 3, 4)


def cat_channels(parts: Sequence[Tensor]) -> Tensor:
    """``torch.cat(parts, dim=1)`` of :math:`(N, C_i, h, w)` maps, in channels-last memory
    order when any part with more than one channel is (``torch.cat`` falls back to the
    default order when a one-channel map, whose order is ambiguous, joins in); parts of
    different dtypes promote as in ``torch.cat``."""
    if len(parts) == 1:
        return parts[0]
    wide = [p for p in parts if p.shape[1] > 1]
    if not any(p.is_contiguous(memory_format=torch.channels_last) for p in wide):
        return torch.cat(list(parts), dim=1)
    N, _, H, W = parts[0].shape
    out = torch.empty(
        (N, sum(p.shape[1] for p in parts), H, W),
        dtype=functools.reduce(torch.promote_types, (p.dtype for p in parts)),
        device=parts[0].device,
        memory_format=torch.channels_last,
    )
    start = 0
    for p in parts:
        out[:, start : start + p.shape[1]] = p
        start += p.shape[1]
    return out


class _ConvBnReLU(nn.Module):
    """A bias-free convolution ``conv`` -> BatchNorm ``bn`` -> ReLU. In training the
    BatchNorm normalises the convolution's output with batch statistics; in eval mode it is
    folded into the convolution's weight and bias (:func:`fold_batchnorm`), one pass over
    the output less. Subclasses say how to convolve with a given weight and bias."""

    #: the output-channel axis of ``conv.weight`` (1 for transposed convolutions)
    OUT_DIM: ClassVar[int] = 0

    def __init__(self, conv: nn.Module, out_channels: int) -> None:
        super().__init__()
        self.conv = conv
        self.bn = nn.BatchNorm2d(out_channels)

    def convolve(self, x: Tensor, weight: Tensor, bias: Tensor | None, *extra: Any) -> Tensor:
        raise NotImplementedError

    def forward(self, x: Tensor, *extra: Any) -> Tensor:
        weight = cast(Tensor, self.conv.weight)
        if self.bn.training:
            # mvskit.nn.batchnorm: the module's BatchNorm, on a wider view of channels-last
            # maps whose width is not a multiple of eight
            return F.relu(batch_norm(self.convolve(x, weight, None, *extra), self.bn), inplace=True)
        weight, bias = fold_batchnorm(weight, None, self.bn, out_dim=self.OUT_DIM)
        return F.relu(self.convolve(x, weight, bias, *extra), inplace=True)


class ConvBnReLU2d(_ConvBnReLU):
    """Conv2d (no bias) -> BatchNorm2d -> ReLU; parameters ``conv.*`` and ``bn.*``."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel_size: int = 3,
        stride: int = 1,
        padding: int | None = None,
    ) -> None:
        padding = kernel_size // 2 if padding is None else padding
        conv = nn.Conv2d(in_channels, out_channels, kernel_size, stride, padding, bias=False)
        super().__init__(conv, out_channels)

    def convolve(self, x: Tensor, weight: Tensor, bias: Tensor | None, *extra: Any) -> Tensor:
        c = cast(nn.Conv2d, self.conv)
        return F.conv2d(x, weight, bias, c.stride, c.padding)


class _DeconvBnReLU(_ConvBnReLU):
    """A transposed convolution -> BatchNorm -> ReLU, built by :meth:`transposed` from the
    four sizes; each one not given is the class's :attr:`DEFAULTS` value."""

    OUT_DIM = 1
    #: kernel_size, stride, padding and output_padding when not given
    DEFAULTS: ClassVar[tuple[int, int, int, int]]

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel_size: int | None = None,
        stride: int | None = None,
        padding: int | None = None,
        output_padding: int | None = None,
    ) -> None:
        given = (kernel_size, stride, padding, output_padding)
        sizes = tuple(d if v is None else v for v, d in zip(given, self.DEFAULTS))
        super().__init__(self.transposed(in_channels, out_channels, *sizes), out_channels)

    @staticmethod
    def transposed(
        cin: int, cout: int, kernel: int, stride: int, pad: int, out_pad: int
    ) -> nn.Module:
        raise NotImplementedError


class DeconvBnReLU2d(_DeconvBnReLU):
    """ConvTranspose2d (no bias) -> BatchNorm2d -> ReLU; ``conv.*`` and ``bn.*``. Defaults:
    kernel 4, stride 2, padding 1, output padding 0."""

    DEFAULTS = (4, 2, 1, 0)

    @staticmethod
    def transposed(
        cin: int, cout: int, kernel: int, stride: int, pad: int, out_pad: int
    ) -> nn.Module:
        return nn.ConvTranspose2d(cin, cout, kernel, stride, pad, out_pad, bias=False)

    def convolve(self, x: Tensor, weight: Tensor, bias: Tensor | None, *extra: Any) -> Tensor:
        c = cast(nn.ConvTranspose2d, self.conv)
        padding = cast("tuple[int, int]", c.padding)  # never a string for transposed convs
        return F.conv_transpose2d(x, weight, bias, c.stride, padding, c.output_padding)


def _triple(v: int | tuple[int, int, int]) -> tuple[int, int, int]:
    return (v, v, v) if isinstance(v, int) else tuple(v)  # type: ignore[return-value]


class PlaneConv3d(nn.Conv3d):
    """A ``Conv3d`` evaluated on the plane-major layout.

    Supported kernels: depth 1 (any padding 0 along D) and depth 3 with stride 1 and
    padding 1 along D (zero padding at both ends of D), which covers every 3-D convolution
    of the cascade regularizers. ``forward(x, depth)`` takes :math:`(B D, C, h, w)`.
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel_size: int | tuple[int, int, int],
        stride: int | tuple[int, int, int] = 1,
        padding: int | tuple[int, int, int] = 0,
        bias: bool = False,
    ) -> None:
        kernel, strides, pads = _triple(kernel_size), _triple(stride), _triple(padding)
        if not (
            (kernel[0] == 1 and pads[0] == 0 and strides[0] == 1)
            or (kernel[0] == 3 and pads[0] == 1 and strides[0] == 1)
        ):
            raise ValueError(
                f"PlaneConv3d supports depth kernels 1 (padding 0) and 3 "
                f"(padding 1) with depth stride 1, got kernel {kernel}, "
                f"stride {strides}, padding {pads}"
            )
        super().__init__(in_channels, out_channels, kernel, strides, pads, bias=bias)

    def forward(  # type: ignore[override]
        self, x: Tensor, depth: int, weight: Tensor | None = None, bias: Tensor | None = None
    ) -> Tensor:
        """``x`` :math:`(B D, C, h, w)`; ``weight``/``bias`` replace the module's (e.g. with
        BatchNorm folded in)."""
        stride = self.stride[1:]
        padding = self.padding[1:]
        w = self.weight if weight is None else weight
        b = self.bias if weight is None else bias
        if w.shape[2] == 1:
            pointwise = w.shape[-2:] == (1, 1) and stride == (1, 1) and padding == (0, 0)
            if w.shape[0] == 1 and pointwise:
                # one output channel: a weighted channel sum (oneDNN is slow at this shape)
                N, C, H, W = x.shape
                if x.is_contiguous(memory_format=torch.channels_last):
                    y = torch.matmul(x.permute(0, 2, 3, 1).reshape(N, H * W, C), w.reshape(C, 1))
                else:
                    y = torch.matmul(w.reshape(1, C), x.reshape(N, C, H * W))
                if b is not None:
                    y = y + b.view(1, 1, 1)
                return y.view(N, 1, H, W)
            return F.conv2d(x, w[:, :, 0], b, stride, padding)
        # depth taps 0, 1, 2 read planes d - 1, d, d + 1 (zeros beyond the ends)
        if depth == 1:
            return F.conv2d(x, w[:, :, 1], b, stride, padding)
        if torch.compiler.is_compiling():
            return _copied_taps(x, w, b, depth, stride, padding, in_place=False)
        if not (DEPTH_TAP_VIEWS and (x.shape[0] == depth or x[0].numel() >= TAP_VIEW_ELEMENTS)):
            # small planes of several batch items, and DEPTH_TAP_VIEWS off
            return _copied_taps(x, w, b, depth, stride, padding, in_place=True)
        if torch.is_grad_enabled() and (
            x.requires_grad or w.requires_grad or (b is not None and b.requires_grad)
        ):
            return cast(Tensor, _DepthTaps.apply(x, w, b, depth, stride, padding))
        return _depth_taps(x, w, b, depth, stride, padding)


#: whether :class:`PlaneConv3d`'s depth taps convolve views of one batch item's planes
#: (:func:`_depth_taps`, with its own backward under autograd); ``False``: each outer tap
#: on a copy of the planes it reads, summed into slices of the output
#: (:func:`_copied_taps`), for comparisons
DEPTH_TAP_VIEWS = True
#: with several batch items, the views are taken for planes of at least this many
#: elements (``C h w``); below, the two more convolution calls per extra item cost more
#: than the copies they save (``benchmarks/bench_train_ops.py --ops taps``)
TAP_VIEW_ELEMENTS = 16384


def _copied_taps(
    x: Tensor,
    weight: Tensor,
    bias: Tensor | None,
    depth: int,
    stride: tuple[int, ...],
    padding: Any,
    in_place: bool,
) -> Tensor:
    """The depth-3 plane convolution with each outer tap on a copy of the planes it reads
    (:func:`_outer_tap`, all batch items at once). ``in_place``: the taps are added into
    slices of the output (autograd differentiates the slices); otherwise, for a compiled
    or exported graph, as whole tensors shifted by one plane (in-place sums into slices
    would become a scatter each, with the shape arithmetic of dynamic sizes; the shifts
    put a zero plane where they leave one)."""
    out = F.conv2d(x, weight[:, :, 1], bias, stride, padding)
    B = x.shape[0] // depth
    planes = x.view(B, depth, *x.shape[1:])
    cl = x.is_contiguous(memory_format=torch.channels_last)
    low = _outer_tap(planes, weight[:, :, 0], slice(None, -1), stride, padding, cl)
    if not in_place:
        high = _outer_tap(planes, weight[:, :, 2], slice(1, None), stride, padding, cl)
        zero = torch.zeros_like(low[:, :1])
        shifted = torch.cat((zero, low), 1) + torch.cat((high, zero), 1)
        return out + shifted.view(out.shape)
    acc = out.view(B, depth, *out.shape[1:])
    acc[:, 1:] += low
    del low
    acc[:, :-1] += _outer_tap(planes, weight[:, :, 2], slice(1, None), stride, padding, cl)
    return out


def _depth_taps(
    x: Tensor,
    weight: Tensor,
    bias: Tensor | None,
    depth: int,
    stride: tuple[int, ...],
    padding: Any,
) -> Tensor:
    """The depth-3 plane convolution of :class:`PlaneConv3d`, ``x`` :math:`(B D, C, h, w)`:
    the middle tap over all planes, then, per batch item, tap 0 of planes ``0 .. D - 2``
    added into planes ``1 .. D - 1`` and tap 2 of planes ``1 .. D - 1`` into ``0 .. D - 2``.
    One item's planes are consecutive in memory (either memory order), so the outer taps
    convolve views, not copies of the planes they read."""
    out = F.conv2d(x, weight[:, :, 1], bias, stride, padding)
    for b in range(x.shape[0] // depth):
        planes = x[b * depth : (b + 1) * depth]
        acc = out[b * depth : (b + 1) * depth]
        acc[1:] += F.conv2d(planes[:-1], weight[:, :, 0], None, stride, padding)
        acc[:-1] += F.conv2d(planes[1:], weight[:, :, 2], None, stride, padding)
    return out


class _DepthTaps(torch.autograd.Function):
    """:func:`_depth_taps` under autograd. The backward runs each tap's convolution
    backward on the same views of the output gradient and of ``x`` (kept as it is, no
    copies of its planes) and adds the input gradients into one buffer; tap ``k``'s weight
    gradient is the sum of its calls'."""

    @staticmethod
    def forward(
        ctx: Any,
        x: Tensor,
        weight: Tensor,
        bias: Tensor | None,
        depth: int,
        stride: tuple[int, ...],
        padding: Any,
    ) -> Tensor:
        ctx.save_for_backward(x, weight)
        ctx.depth, ctx.stride, ctx.padding = depth, list(stride), list(padding)
        ctx.has_bias = bias is not None
        return _depth_taps(x, weight, bias, depth, stride, padding)

    @staticmethod
    @once_differentiable  # a gradient of the gradient raises instead of reading as zero
    def backward(ctx: Any, grad: Tensor) -> tuple[Tensor | None, ...]:
        x, weight = ctx.saved_tensors
        D, stride, padding = ctx.depth, ctx.stride, ctx.padding
        need_x, need_w, need_b = ctx.needs_input_grad[:3]
        fmt = (
            torch.channels_last
            if x.is_contiguous(memory_format=torch.channels_last)
            else torch.contiguous_format
        )
        grad = grad.contiguous(memory_format=fmt)
        taps = [weight[:, :, k].contiguous() for k in range(3)]
        Co = weight.shape[0]

        def backward(g: Tensor, inp: Tensor, tap: int, with_bias: bool) -> tuple:
            return torch.ops.aten.convolution_backward(
                g,
                inp,
                taps[tap],
                [Co] if with_bias else None,
                stride,
                padding,
                [1, 1],
                False,
                [0, 0],
                1,
                [need_x, need_w, with_bias],
            )

        g_x, g_mid, g_bias = backward(grad, x, 1, bool(need_b and ctx.has_bias))
        g_low = torch.zeros_like(taps[0]) if need_w else None
        g_high = torch.zeros_like(taps[2]) if need_w else None
        for b in range(x.shape[0] // D):
            item = slice(b * D, (b + 1) * D)
            planes, g = x[item], grad[item]
            # tap 0: output planes 1 .. D - 1 read input planes 0 .. D - 2
            gi, gw, _ = backward(g[1:], planes[:-1], 0, False)
            if need_x:
                g_x[b * D : (b + 1) * D - 1] += gi
            if need_w:
                g_low += gw
            # tap 2: output planes 0 .. D - 2 read input planes 1 .. D - 1
            gi, gw, _ = backward(g[:-1], planes[1:], 2, False)
            if need_x:
                g_x[b * D + 1 : (b + 1) * D] += gi
            if need_w:
                g_high += gw
        g_weight = None
        if g_low is not None and g_high is not None:
            g_weight = torch.stack((g_low, g_mid, g_high), 2)
        return g_x, g_weight, g_bias, None, None, None


def _outer_tap(
    planes: Tensor,
    weight: Tensor,
    src: slice,
    stride: tuple[int, ...],
    padding: Any,
    channels_last: bool,
) -> Tensor:
    """The 2-D convolution of the planes ``src`` of ``planes`` :math:`(B, D, C, h, w)`
    with one depth tap's ``weight``, as :math:`(B, D - 1, C_{out}, h', w')`; with
    ``channels_last`` the planes are convolved in that memory order (oneDNN's for them)."""
    B, D = planes.shape[:2]
    part = planes[:, src].reshape(B * (D - 1), *planes.shape[2:])
    if channels_last and not part.is_contiguous(memory_format=torch.channels_last):
        part = part.contiguous(memory_format=torch.channels_last)
    y = F.conv2d(part, weight, None, stride, padding)
    return y.view(B, D - 1, *y.shape[1:])


def fold_batchnorm(
    weight: Tensor, bias: Tensor | None, bn: nn.BatchNorm2d, out_dim: int = 0
) -> tuple[Tensor, Tensor]:
    """``(weight, bias)`` of a convolution followed by an eval-mode BatchNorm, as one
    convolution (``out_dim``: the weight's output-channel axis, 1 for transposed convs)."""
    assert bn.running_var is not None and bn.running_mean is not None
    scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    shape = [1] * weight.dim()
    shape[out_dim] = -1
    folded_bias = bn.bias - bn.running_mean * scale
    if bias is not None:
        folded_bias = folded_bias + bias * scale
    return weight * scale.view(shape), folded_bias


class PlaneConvBnReLU3d(_ConvBnReLU):
    """:class:`PlaneConv3d` (no bias) -> BatchNorm -> ReLU; ``conv.*`` and ``bn.*``.
    ``forward(x, depth)`` takes the plane-major :math:`(B D, C, h, w)`."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel_size: int | tuple[int, int, int] = 3,
        stride: int | tuple[int, int, int] = 1,
        padding: int | tuple[int, int, int] = 1,
    ) -> None:
        conv = PlaneConv3d(in_channels, out_channels, kernel_size, stride, padding)
        super().__init__(conv, out_channels)

    def convolve(self, x: Tensor, weight: Tensor, bias: Tensor | None, *extra: Any) -> Tensor:
        (depth,) = extra
        return cast(PlaneConv3d, self.conv)(x, depth, weight, bias)


class PlaneDeconvBnReLU3d(_DeconvBnReLU):
    """``ConvTranspose3d`` with a depth-1 kernel (no bias) -> BatchNorm -> ReLU on the
    plane-major layout; ``conv.*`` (weight :math:`(C_{in}, C_{out}, 1, k, k)`) and ``bn.*``.
    Defaults: kernel 3, stride 2, padding 1, output padding 1."""

    DEFAULTS = (3, 2, 1, 1)

    @staticmethod
    def transposed(
        cin: int, cout: int, kernel: int, stride: int, pad: int, out_pad: int
    ) -> nn.Module:
        k, st, p, op = (
            (1, kernel, kernel),
            (1, stride, stride),
            (0, pad, pad),
            (0, out_pad, out_pad),
        )
        return nn.ConvTranspose3d(cin, cout, k, st, p, op, bias=False)

    def convolve(self, x: Tensor, weight: Tensor, bias: Tensor | None, *extra: Any) -> Tensor:
        c = cast(nn.ConvTranspose3d, self.conv)
        args: tuple[Any, ...] = (c.stride[1:], c.padding[1:], c.output_padding[1:])
        return F.conv_transpose2d(x, weight[:, :, 0], bias, *args)

    def add_to(self, skip: Tensor, x: Tensor) -> Tensor:
        """``skip + self(x)``. Without autograd in eval mode it is formed in place in
        ``skip``, one band of output rows at a time (:func:`~mvskit.nn.bands.row_bands`),
        so the block's full-size output never exists. With kernel ``k``, stride ``s`` and
        padding ``p`` along the rows, output row ``o`` sums the input rows ``i`` with
        ``0 <= o + p - s i < k``, so output rows ``R0 .. R1 - 1`` are the transposed
        convolution of input rows ``ceil((R0 + p - k + 1) / s) .. (R1 - 1 + p) // s``
        (clipped to the map), cropped. Otherwise (autograd, training mode, an output
        size that is not the block's output for ``x``, output padding rows that no input
        row reaches) the full output is formed and ``skip`` added to it (in place in that
        output without autograd)."""
        if not self._bandable(skip, x):
            z = self(x)
            return skip + z if torch.is_grad_enabled() else z.add_(skip)
        weight, bias = fold_batchnorm(
            cast(Tensor, self.conv.weight), None, self.bn, out_dim=self.OUT_DIM
        )
        (k, _), (s, sw), (p, pw), (_, opw) = self._plane_sizes()
        N, _, H, W = x.shape
        # bands of s output rows per input row of a band of input pixels
        band_rows = s * max(1, bands.BAND_PIXELS // (N * W))
        for band in row_bands(skip.shape[-2], 1, band_rows):
            r0, r1 = band.start, band.stop
            i0 = max(0, -((k - 1 - r0 - p) // s))  # ceil((r0 + p - k + 1) / s)
            i1 = min(H, (r1 - 1 + p) // s + 1)
            # output padding rows up to a multiple of the stride: only bias rows are
            # appended (cropped below), and oneDNN runs that shape several times faster
            # (1.3-1.7x on the reg2d bands here) with the same values
            op = -((i1 - i0 - 1) * s + k) % s
            w_args = ((s, sw), (0, pw), (op, opw))
            part = F.conv_transpose2d(x[:, :, i0:i1], weight[:, :, 0], bias, *w_args)
            first = r0 + p - s * i0  # the band's first row in ``part``
            skip[:, :, r0:r1].add_(part[:, :, first : first + r1 - r0].relu_())
            del part
        return skip

    def _plane_sizes(self) -> tuple[tuple[int, int], ...]:
        """(kernel, stride, padding, output padding), each (rows, columns), of the plane
        transposed convolution."""
        c = cast(nn.ConvTranspose3d, self.conv)
        sizes = (c.kernel_size, c.stride, cast("tuple[int, ...]", c.padding), c.output_padding)
        return tuple((int(v[1]), int(v[2])) for v in sizes)

    def _bandable(self, skip: Tensor, x: Tensor) -> bool:
        """Whether :meth:`add_to` can form the sum in place in bands."""
        if torch.is_grad_enabled() or self.bn.training or x.dim() != 4 or skip.dim() != 4:
            return False
        if torch.compiler.is_compiling():  # a graph plans its own memory (row_bands)
            return False
        (k, kw), (s, sw), (p, pw), (op, opw) = self._plane_sizes()
        H, W = x.shape[-2:]
        out = ((H - 1) * s - 2 * p + k + op, (W - 1) * sw - 2 * pw + kw + opw)
        if tuple(skip.shape) != (x.shape[0], self.bn.num_features, *out):
            return False
        # every output row must be reached by an input row (no rows of bias only)
        return k >= s and out[0] - 1 + p <= (H - 1) * s + k - 1


def grouped_mean(x: Tensor, dim: int, groups: int) -> Tensor:
    """Mean over ``groups`` contiguous blocks of axis ``dim`` (channel ``c`` is in group
    ``c // (C / groups)``)."""
    size = x.shape[dim]
    if size % groups:
        raise ValueError(f"{size} channels cannot be split into {groups} equal groups")
    shape = list(x.shape)
    shape[dim : dim + 1] = [groups, size // groups]
    return x.reshape(shape).mean(dim + 1)


__all__ = [
    "ConvBnReLU2d",
    "DeconvBnReLU2d",
    "PlaneConv3d",
    "PlaneConvBnReLU3d",
    "PlaneDeconvBnReLU3d",
    "cat_channels",
    "fold_batchnorm",
    "from_plane_major",
    "grouped_mean",
    "to_plane_major",
]
