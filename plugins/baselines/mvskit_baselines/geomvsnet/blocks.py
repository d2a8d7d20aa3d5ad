"""Geometry-conditioned residual blocks and sparse "closest" pooling of GeoMVSNet.

A geometry block concatenates a one-channel geometry map to its input before each of its
two convolutions (``concat(x, g1)`` before the first, ``concat(g2, y)`` -- geometry first
-- before the second) and adds a projected shortcut of the concatenated input:

``y = ReLU(BN(conv1(cat(x, g1)))); y = BN(conv2(cat(g2, y)));
out = ReLU(y + BN(proj(cat(x, g1))))``

Without geometry (``g = None``) nothing is concatenated. The 2-D block strides its first
conv (so ``g2`` is at the output resolution) and projects with a 1x1 conv; the 3-D block
(cost volumes, kernels (1, k, k), plane-major layout of :mod:`mvskit.nn.layers`) strides
its second conv (both geometry maps at the input resolution) and projects with a (1, 3, 3)
conv. Convolutions have no bias.
"""

from __future__ import annotations

import functools

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from mvskit.nn import PlaneConv3d, cat_channels, fold_batchnorm
from mvskit.nn.bands import row_bands


def _cat(first: Tensor | None, second: Tensor | None) -> Tensor:
    return cat_channels([t for t in (first, second) if t is not None])


class GeoBlock2d(nn.Module):
    """:math:`(B, C_{in}, h, w)` -> :math:`(B, C_{out}, h / s, w / s)` with geometry maps
    ``g1`` at the input and ``g2`` at the output resolution (``geo`` channels each)."""

    def __init__(self, in_channels: int, out_channels: int, stride: int, geo: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels + geo, out_channels, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(out_channels)
        self.conv2 = nn.Conv2d(out_channels + geo, out_channels, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(out_channels)
        self.shortcut_conv = nn.Conv2d(in_channels + geo, out_channels, 1, stride, bias=False)
        self.shortcut_bn = nn.BatchNorm2d(out_channels)

    def forward(self, x: Tensor, g1: Tensor | None, g2: Tensor | None) -> Tensor:
        x = _cat(x, g1)
        y = F.relu(self.bn1(self.conv1(x)), inplace=True)
        y = self.bn2(self.conv2(_cat(g2, y)))
        return F.relu(y + self.shortcut_bn(self.shortcut_conv(x)), inplace=True)


class GeoBlock3d(nn.Module):
    """Plane-major :math:`(B D, C_{in}, h, w)` -> :math:`(B D, C_{out}, h / s, w / s)`;
    geometry maps :math:`(B D, geo, h, w)` at the input resolution."""

    def __init__(self, in_channels: int, out_channels: int, stride: int, geo: int = 1) -> None:
        super().__init__()
        kernel, pad = (1, 3, 3), (0, 1, 1)
        self.conv1 = PlaneConv3d(in_channels + geo, out_channels, kernel, 1, pad)
        self.bn1 = nn.BatchNorm2d(out_channels)
        self.conv2 = PlaneConv3d(out_channels + geo, out_channels, kernel, (1, stride, stride), pad)
        self.bn2 = nn.BatchNorm2d(out_channels)
        self.shortcut_conv = PlaneConv3d(
            in_channels + geo, out_channels, kernel, (1, stride, stride), pad
        )
        self.shortcut_bn = nn.BatchNorm2d(out_channels)

    def forward(self, x: Tensor, g1: Tensor | None, g2: Tensor | None, depth: int) -> Tensor:
        if not (self.bn1.training or torch.is_grad_enabled()):
            return self._banded(x, g1, g2)
        x = _cat(x, g1)
        if self.bn1.training:
            y = F.relu(self.bn1(self.conv1(x, depth)), inplace=True)
            y = self.bn2(self.conv2(_cat(g2, y), depth))
            return F.relu(y + self.shortcut_bn(self.shortcut_conv(x, depth)), inplace=True)
        # eval with autograd: BatchNorm folded into the convolutions
        y = F.relu(
            self.conv1(x, depth, *fold_batchnorm(self.conv1.weight, None, self.bn1)), inplace=True
        )
        y = self.conv2(_cat(g2, y), depth, *fold_batchnorm(self.conv2.weight, None, self.bn2))
        shortcut = self.shortcut_conv(
            x, depth, *fold_batchnorm(self.shortcut_conv.weight, None, self.shortcut_bn)
        )
        return F.relu(y.add_(shortcut), inplace=True)

    def _banded(self, x: Tensor, g1: Tensor | None, g2: Tensor | None) -> Tensor:
        """Eval without autograd: BatchNorm folded into the convolutions, the output formed
        one band of output rows at a time (:func:`~mvskit.nn.bands.row_bands`), so neither
        concatenation nor the first convolution's output exists at full size. Output rows
        ``r0 .. r1 - 1`` of the strided convolutions (3x3, padding 1, stride ``s``) read
        rows ``s r0 - 1 .. s (r1 - 1) + 1`` of their inputs, and the first convolution's
        rows there read one row more on each side; rows outside the map are zeros, as the
        padding is."""
        w1, b1 = fold_batchnorm(self.conv1.weight, None, self.bn1)
        w2, b2 = fold_batchnorm(self.conv2.weight, None, self.bn2)
        ws, bs = fold_batchnorm(self.shortcut_conv.weight, None, self.shortcut_bn)
        w1, w2, ws = w1[:, :, 0], w2[:, :, 0], ws[:, :, 0]
        s = self.conv2.stride[1]
        N, _, H, W = x.shape
        Ho, Wo = (H - 1) // s + 1, (W - 1) // s + 1
        layout = (
            torch.channels_last
            if x.is_contiguous(memory_format=torch.channels_last)
            else torch.contiguous_format
        )
        out = torch.empty(
            (N, w2.shape[0], Ho, Wo), dtype=x.dtype, device=x.device, memory_format=layout
        )
        for band in row_bands(Ho, N * Wo):
            r0, r1 = band.start, band.stop
            lo, hi = s * r0 - 1, s * (r1 - 1) + 2  # rows the strided convolutions read
            q0, q1 = max(0, lo), min(H, hi)  # of them, those inside the map
            xin = _band_of([(x, 0), (g1, 0)], q0 - 1, q1 + 1, layout)
            y = F.relu(F.conv2d(xin, w1, b1, padding=(0, 1)), inplace=True)  # rows q0 .. q1 - 1
            yin = _band_of([(g2, 0), (y, q0)], lo, hi, layout)
            z = F.conv2d(yin, w2, b2, stride=s, padding=(0, 1))
            del y, yin
            start = lo - (q0 - 1)  # row lo in xin
            z.add_(F.conv2d(xin[:, :, start : start + hi - lo], ws, bs, stride=s, padding=(0, 1)))
            out[:, :, r0:r1] = z.relu_()
            del xin, z
        return out


def _band_of(
    parts: list[tuple[Tensor | None, int]], lo: int, hi: int, layout: torch.memory_format
) -> Tensor:
    """Rows ``lo .. hi - 1`` of the concatenation along the channels of ``parts``, each a
    map and the global row of its row 0 (0 for a full map, its first row for a band), with
    zeros where a part has no row (outside the map, as the convolutions' padding)."""
    maps = [(t, base) for t, base in parts if t is not None]
    N, _, _, W = maps[0][0].shape
    out = torch.empty(
        (N, sum(t.shape[1] for t, _ in maps), hi - lo, W),
        dtype=functools.reduce(torch.promote_types, (t.dtype for t, _ in maps)),
        device=maps[0][0].device,
        memory_format=layout,
    )
    channel = 0
    for t, base in maps:
        a, b, c = max(lo, base), min(hi, base + t.shape[2]), t.shape[1]
        out[:, channel : channel + c, a - lo : b - lo] = t[:, :, a - base : b - base]
        out[:, channel : channel + c, : a - lo] = 0
        out[:, channel : channel + c, b - lo :] = 0
        channel += c
    return out


#: Offset that marks invalid pixels in :func:`closest_pool` (normalised depths are ~[0, 1]).
LARGE = 600.0


def closest_pool(d: Tensor, valid: Tensor) -> tuple[Tensor, Tensor]:
    """2x2 stride-2 pooling of a sparse map keeping the **smallest valid** value.

    Where a window holds no valid pixel the result is the smallest value of the window
    and the mask 0. Computed as GeoMVSNet does (max-pooling of ``-(1 - m) 600 - d``).

    Args:
        d: :math:`(B, 1, h, w)` values; valid: :math:`(B, 1, h, w)` 0/1 mask.

    Returns:
        ``(pooled, pooled_mask)`` at :math:`(h / 2, w / 2)`.
    """
    encoded = -(1 - valid) * LARGE - d
    pooled = -F.max_pool2d(encoded, 2, 2)
    mask = F.max_pool2d(valid, 2, 2)
    return pooled - (1 - mask) * LARGE, mask
