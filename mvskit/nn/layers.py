"""Convolution blocks.

Cost volumes inside regularizers are kept in the *plane-major* layout
:math:`(B D, C, h, w)`: every depth plane is an image of the batch, so kernels of depth 1
run as plain 2-D convolutions (oneDNN's fast path) and a 3x3x3 kernel runs as one 2-D
convolution producing the three depth taps at once, followed by two shifted additions.
Weights are stored with the 3-D shapes of :class:`torch.nn.Conv3d` /
:class:`torch.nn.ConvTranspose3d`, so checkpoints of 3-D implementations load unchanged.
BatchNorm over the plane-major layout is :class:`torch.nn.BatchNorm2d`, whose statistics
(over B, D, h, w) equal those of ``BatchNorm3d`` over :math:`(B, C, D, h, w)`.
"""

from __future__ import annotations

import torch.nn.functional as F
from torch import Tensor, nn


def to_plane_major(volume: Tensor) -> Tensor:
    """:math:`(B, C, D, h, w)` -> :math:`(B D, C, h, w)`."""
    B, C, D, H, W = volume.shape
    return volume.permute(0, 2, 1, 3, 4).reshape(B * D, C, H, W)


def from_plane_major(planes: Tensor, depth: int) -> Tensor:
    """:math:`(B D, C, h, w)` -> :math:`(B, C, D, h, w)`."""
    BD, C, H, W = planes.shape
    return planes.reshape(BD // depth, depth, C, H, W).permute(0, 2, 1, 3, 4)


class ConvBnReLU2d(nn.Module):
    """Conv2d (no bias) -> BatchNorm2d -> ReLU; parameters ``conv.*`` and ``bn.*``."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel_size: int = 3,
        stride: int = 1,
        padding: int | None = None,
    ) -> None:
        super().__init__()
        padding = kernel_size // 2 if padding is None else padding
        self.conv = nn.Conv2d(in_channels, out_channels, kernel_size, stride, padding, bias=False)
        self.bn = nn.BatchNorm2d(out_channels)

    def forward(self, x: Tensor) -> Tensor:
        return F.relu(self.bn(self.conv(x)), inplace=True)


class DeconvBnReLU2d(nn.Module):
    """ConvTranspose2d (no bias) -> BatchNorm2d -> ReLU; ``conv.*`` and ``bn.*``."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel_size: int = 4,
        stride: int = 2,
        padding: int = 1,
        output_padding: int = 0,
    ) -> None:
        super().__init__()
        self.conv = nn.ConvTranspose2d(
            in_channels, out_channels, kernel_size, stride, padding, output_padding, bias=False
        )
        self.bn = nn.BatchNorm2d(out_channels)

    def forward(self, x: Tensor) -> Tensor:
        return F.relu(self.bn(self.conv(x)), inplace=True)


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

    def forward(self, x: Tensor, depth: int) -> Tensor:  # type: ignore[override]
        stride = self.stride[1:]
        padding = self.padding[1:]
        w = self.weight
        if w.shape[2] == 1:
            return F.conv2d(x, w[:, :, 0], self.bias, stride, padding)
        out_ch = w.shape[0]
        taps = w.permute(2, 0, 1, 3, 4).reshape(3 * out_ch, w.shape[1], w.shape[3], w.shape[4])
        y = F.conv2d(x, taps, None, stride, padding)
        BD, _, H, W = y.shape
        y = y.view(BD // depth, depth, 3, out_ch, H, W)
        out = y[:, :, 1].clone()
        if depth > 1:
            out[:, 1:] += y[:, :-1, 0]
            out[:, :-1] += y[:, 1:, 2]
        out = out.view(BD, out_ch, H, W)
        if self.bias is not None:
            out = out + self.bias.view(1, -1, 1, 1)
        return out


class PlaneConvBnReLU3d(nn.Module):
    """:class:`PlaneConv3d` (no bias) -> BatchNorm -> ReLU; ``conv.*`` and ``bn.*``."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel_size: int | tuple[int, int, int] = 3,
        stride: int | tuple[int, int, int] = 1,
        padding: int | tuple[int, int, int] = 1,
    ) -> None:
        super().__init__()
        self.conv = PlaneConv3d(in_channels, out_channels, kernel_size, stride, padding)
        self.bn = nn.BatchNorm2d(out_channels)

    def forward(self, x: Tensor, depth: int) -> Tensor:
        return F.relu(self.bn(self.conv(x, depth)), inplace=True)


class PlaneDeconvBnReLU3d(nn.Module):
    """``ConvTranspose3d`` with a depth-1 kernel (no bias) -> BatchNorm -> ReLU on the
    plane-major layout; ``conv.*`` (weight :math:`(C_{in}, C_{out}, 1, k, k)`) and ``bn.*``."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel_size: int = 3,
        stride: int = 2,
        padding: int = 1,
        output_padding: int = 1,
    ) -> None:
        super().__init__()
        self.conv = nn.ConvTranspose3d(
            in_channels,
            out_channels,
            (1, kernel_size, kernel_size),
            (1, stride, stride),
            (0, padding, padding),
            (0, output_padding, output_padding),
            bias=False,
        )
        self.bn = nn.BatchNorm2d(out_channels)

    def forward(self, x: Tensor) -> Tensor:
        c = self.conv
        y = F.conv_transpose2d(
            x, c.weight[:, :, 0], None, c.stride[1:], c.padding[1:], c.output_padding[1:]
        )
        return F.relu(self.bn(y), inplace=True)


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
    "from_plane_major",
    "grouped_mean",
    "to_plane_major",
]
