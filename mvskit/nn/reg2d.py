"""The "reg2d" cost regularizer of MVSTER and ICG-MVSNet.

A U-Net over the cost volume whose strided layers and decoder use (1, 3, 3) kernels (they
never mix depth planes) while three 3x3x3 layers mix along D. Layer table, with input
channels ``G`` and base width ``b``:

====== ======================== ============== ========== ========
layer  op                       channels       kernel     stride
====== ======================== ============== ========== ========
conv0  conv-BN-ReLU             G -> b         (1, 3, 3)  1
conv1  conv-BN-ReLU             b -> 2b        (1, 3, 3)  (1, 2, 2)
conv2  conv-BN-ReLU             2b -> 2b       3x3x3      1
conv3  conv-BN-ReLU             2b -> 4b       (1, 3, 3)  (1, 2, 2)
conv4  conv-BN-ReLU             4b -> 4b       3x3x3      1
conv5  conv-BN-ReLU             4b -> 8b       (1, 3, 3)  (1, 2, 2)
conv6  conv-BN-ReLU             8b -> 8b       3x3x3      1
conv7  deconv-BN-ReLU           8b -> 4b       (1, 3, 3)  (1, 2, 2)
conv9  deconv-BN-ReLU           4b -> 2b       (1, 3, 3)  (1, 2, 2)
conv11 deconv-BN-ReLU           2b -> b        (1, 3, 3)  (1, 2, 2)
prob   conv with bias           b -> 1         1x1x1      1
====== ======================== ============== ========== ========

``y = conv6(conv5(x4)); y = x4 + conv7(y); y = x2 + conv9(y); y = x0 + conv11(y)``, with
``x0 = conv0(x)``, ``x2 = conv2(conv1(x0))``, ``x4 = conv4(conv3(x2))``. Stage maps must be
multiples of 8. Without autograd each skip sum is formed in place, one band of rows at a
time (:meth:`~mvskit.nn.layers.PlaneDeconvBnReLU3d.add_to`): the full-resolution output
of ``conv11`` never exists beside ``x0`` (same values; see :mod:`mvskit.nn.bands`).
"""

from __future__ import annotations

from typing import Any

from torch import Tensor, nn

from mvskit.nn.layers import PlaneConv3d, PlaneConvBnReLU3d, PlaneDeconvBnReLU3d, to_plane_major


class Reg2d(nn.Module):
    """reg2d on :math:`(B, G, D, h, w)` -> logits :math:`(B, D, h, w)`."""

    size_multiple = 8

    def __init__(self, in_channels: int, base_channels: int = 8) -> None:
        super().__init__()
        b = base_channels
        flat: dict[str, Any] = dict(kernel_size=(1, 3, 3), padding=(0, 1, 1))
        down: dict[str, Any] = dict(kernel_size=(1, 3, 3), stride=(1, 2, 2), padding=(0, 1, 1))
        self.conv0 = PlaneConvBnReLU3d(in_channels, b, **flat)
        self.conv1 = PlaneConvBnReLU3d(b, 2 * b, **down)
        self.conv2 = PlaneConvBnReLU3d(2 * b, 2 * b, 3, 1, 1)
        self.conv3 = PlaneConvBnReLU3d(2 * b, 4 * b, **down)
        self.conv4 = PlaneConvBnReLU3d(4 * b, 4 * b, 3, 1, 1)
        self.conv5 = PlaneConvBnReLU3d(4 * b, 8 * b, **down)
        self.conv6 = PlaneConvBnReLU3d(8 * b, 8 * b, 3, 1, 1)
        self.conv7 = PlaneDeconvBnReLU3d(8 * b, 4 * b)
        self.conv9 = PlaneDeconvBnReLU3d(4 * b, 2 * b)
        self.conv11 = PlaneDeconvBnReLU3d(2 * b, b)
        self.prob = PlaneConv3d(b, 1, 1, 1, 0, bias=True)

    def forward(self, cost: Tensor) -> Tensor:
        B, _, D, H, W = cost.shape
        x = to_plane_major(cost)
        x0 = self.conv0(x, D)
        del x  # the plane-major copy of the cost volume
        x2 = self.conv2(self.conv1(x0, D), D)
        x4 = self.conv4(self.conv3(x2, D), D)
        y = self.conv6(self.conv5(x4, D), D)
        for up, skip in ((self.conv7, x4), (self.conv9, x2), (self.conv11, x0)):
            # without autograd: skip += up(y) in place, in bands of rows
            y = up.add_to(skip, y)
        del x0, x2, x4
        return self.prob(y, D).view(B, D, H, W)
