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

import torch.nn.functional as F
from torch import Tensor, nn

from mvskit.nn import PlaneConv3d, cat_channels, fold_batchnorm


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
        x = _cat(x, g1)
        if self.bn1.training:
            y = F.relu(self.bn1(self.conv1(x, depth)), inplace=True)
            y = self.bn2(self.conv2(_cat(g2, y), depth))
            return F.relu(y + self.shortcut_bn(self.shortcut_conv(x, depth)), inplace=True)
        # eval: BatchNorm folded into the convolutions, the sum formed in place
        y = F.relu(
            self.conv1(x, depth, *fold_batchnorm(self.conv1.weight, None, self.bn1)), inplace=True
        )
        y = self.conv2(_cat(g2, y), depth, *fold_batchnorm(self.conv2.weight, None, self.bn2))
        shortcut = self.shortcut_conv(
            x, depth, *fold_batchnorm(self.shortcut_conv.weight, None, self.shortcut_bn)
        )
        return F.relu(y.add_(shortcut), inplace=True)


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
