"""The four-level feature pyramid of the MVSNet cascade lineage (MVSTER, ICG-MVSNet).

Bottom-up, with ``b`` the base width (CBR = conv-BN-ReLU, convs without bias):

- ``conv0``: CBR 3->b k3, CBR b->b k3 (stride 1)
- ``conv1``: CBR b->2b k5 s2 p2, 2 x CBR 2b->2b k3 (stride 2)
- ``conv2``: CBR 2b->4b k5 s2 p2, 2 x CBR k3 (stride 4)
- ``conv3``: CBR 4b->8b k5 s2 p2, 2 x CBR k3 (stride 8)

Top-down at 8b channels: ``t = out1``-input ``c3``; then three times
``t = up2(t) + lateral_k(inner_k(c))`` for ``c = c2, c1, c0``, where ``up2`` is bilinear x2
with ``align_corners=True`` (:func:`~mvskit.nn.upsample.upsample2x`: under autograd with a
separable backward) and ``inner_k`` a 1x1 conv with bias. ``lateral_k`` is the
identity in the plain pyramid (ICG-MVSNet puts its Intra-View Fusion there). Without
autograd the sum is formed in place, and with the identity lateral in bands of rows
(:func:`row_bands`: ``inner`` of a band of ``c`` is that band of ``inner(c)``),
so the wide 1x1 output never exists at full size; a lateral block with an
``accumulate(top, inner, skip)`` method computes ``top + lateral(inner(skip))`` itself, with
and without autograd (Intra-View Fusion: in place without autograd, pooling the narrow skip
map; with autograd, the gating and the sum as one function). Outputs
(convs without bias, no BN): ``out1`` 1x1 8b->8b at stride 8, ``out2..4`` 3x3 to 4b, 2b, b
at strides 4, 2, 1.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor, nn

from mvskit.nn.bands import row_bands
from mvskit.nn.layers import ConvBnReLU2d
from mvskit.nn.upsample import upsample2x


def add_inner_in_bands(top: Tensor, inner: nn.Module, skip: Tensor) -> Tensor:
    """``top += inner(skip)`` in place, one band of rows at a time, for a pointwise
    ``inner`` (a 1x1 convolution): the sum of the full-size maps without the full-size
    ``inner(skip)``. Returns ``top``."""
    for rows in row_bands(skip.shape[-2], skip.shape[-1]):
        top[:, :, rows].add_(inner(skip[:, :, rows]))
    return top


class FPN4(nn.Module):
    """Feature pyramid: images :math:`(N, 3, H, W)` -> four maps, coarse to fine, with
    ``8b, 4b, 2b, b`` channels at strides 8, 4, 2, 1 (H, W multiples of 8)."""

    def __init__(
        self, base_channels: int = 8, lateral: Callable[[int], nn.Module] | None = None
    ) -> None:
        super().__init__()
        b = base_channels
        self.conv0 = nn.Sequential(ConvBnReLU2d(3, b, 3), ConvBnReLU2d(b, b, 3))
        self.conv1 = nn.Sequential(
            ConvBnReLU2d(b, 2 * b, 5, 2, 2),
            ConvBnReLU2d(2 * b, 2 * b, 3),
            ConvBnReLU2d(2 * b, 2 * b, 3),
        )
        self.conv2 = nn.Sequential(
            ConvBnReLU2d(2 * b, 4 * b, 5, 2, 2),
            ConvBnReLU2d(4 * b, 4 * b, 3),
            ConvBnReLU2d(4 * b, 4 * b, 3),
        )
        self.conv3 = nn.Sequential(
            ConvBnReLU2d(4 * b, 8 * b, 5, 2, 2),
            ConvBnReLU2d(8 * b, 8 * b, 3),
            ConvBnReLU2d(8 * b, 8 * b, 3),
        )
        top = 8 * b
        self.inner1 = nn.Conv2d(4 * b, top, 1, bias=True)
        self.inner2 = nn.Conv2d(2 * b, top, 1, bias=True)
        self.inner3 = nn.Conv2d(b, top, 1, bias=True)
        self.out1 = nn.Conv2d(top, 8 * b, 1, bias=False)
        self.out2 = nn.Conv2d(top, 4 * b, 3, padding=1, bias=False)
        self.out3 = nn.Conv2d(top, 2 * b, 3, padding=1, bias=False)
        self.out4 = nn.Conv2d(top, b, 3, padding=1, bias=False)
        self.lateral = nn.ModuleList(
            [lateral(top) if lateral is not None else nn.Identity() for _ in range(3)]
        )
        self.channels = [8 * b, 4 * b, 2 * b, b]
        self.strides = [8, 4, 2, 1]

    def forward(self, images: Tensor) -> list[Tensor]:
        # in eval mode the convolutions run in channels-last memory order (oneDNN's faster
        # layout on CPU, about 1.4x here) and the outputs are handed on in the default order;
        # training keeps the default order, whose BatchNorm statistics follow the official
        # summation order
        if not self.training:
            images = images.contiguous(memory_format=torch.channels_last)
        c0 = self.conv0(images)
        c1 = self.conv1(c0)
        c2 = self.conv2(c1)
        c3 = self.conv3(c2)
        outs = [self.out1(c3)]
        top = c3
        for inner, lateral, out, skip in zip(
            (self.inner1, self.inner2, self.inner3),
            self.lateral,
            (self.out2, self.out3, self.out4),
            (c2, c1, c0),
        ):
            top = upsample2x(top)
            accumulate = getattr(lateral, "accumulate", None)
            if accumulate is not None:
                top = accumulate(top, inner, skip)
            elif torch.is_grad_enabled():
                top = top + lateral(inner(skip))
            elif isinstance(lateral, nn.Identity):
                add_inner_in_bands(top, inner, skip)
            else:
                top.add_(lateral(inner(skip)))
            outs.append(out(top))
        return [o.contiguous() for o in outs] if not self.training else outs
