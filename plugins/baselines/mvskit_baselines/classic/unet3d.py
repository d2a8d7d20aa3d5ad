"""``baselines.unet3d``: the MVSNet / CasMVSNet 3D U-Net cost regularizer.

Full 3x3x3 convolutions (conv-BN-ReLU, no bias) with base width ``b`` on the cost volume
:math:`(B, G, D, h, w)`:

- ``x0 = conv0(G -> b)``; ``x2 = conv2(conv1(x0))`` at ``2b`` (conv1 stride 2);
  ``x4 = conv4(conv3(x2))`` at ``4b``; ``y = conv6(conv5(x4))`` at ``8b`` (conv3, conv5
  stride 2);
- ``y = x4 + conv7(y); y = x2 + conv9(y); y = x0 + conv11(y)`` with transposed 3x3x3
  conv-BN-ReLU (stride 2, padding 1, output padding 1);
- logits = ``prob(y)``, a 3x3x3 conv ``b -> 1`` without bias.

Strides are 2 along D too (``downsample_depth``, as the official networks), so D is
padded with zero planes at the far end of the index range to a multiple of 8 and the
logits cropped back; with ``downsample_depth: false`` the strides are (1, 2, 2) and any D
works unpadded. Stage maps must be multiples of 8.
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

import torch.nn.functional as F
from pydantic import Field
from torch import Tensor, nn

from mvskit.kernel.config import ComponentConfig
from mvskit.kernel.interfaces import Regularizer
from mvskit.kernel.records import RegularizerSpec, StageContext


class ConvBnReLU3d(nn.Module):
    """Conv3d (no bias) -> BatchNorm3d -> ReLU; ``conv.*`` and ``bn.*``."""

    def __init__(self, cin: int, cout: int, stride: tuple[int, int, int] = (1, 1, 1)) -> None:
        super().__init__()
        self.conv = nn.Conv3d(cin, cout, 3, stride, 1, bias=False)
        self.bn = nn.BatchNorm3d(cout)

    def forward(self, x: Tensor) -> Tensor:
        return F.relu(self.bn(self.conv(x)), inplace=True)


class DeconvBnReLU3d(nn.Module):
    """ConvTranspose3d (k3, p1, output padding = stride - 1, no bias) -> BN -> ReLU."""

    def __init__(self, cin: int, cout: int, stride: tuple[int, int, int]) -> None:
        super().__init__()
        out_pad = (stride[0] - 1, stride[1] - 1, stride[2] - 1)
        self.conv = nn.ConvTranspose3d(cin, cout, 3, stride, 1, out_pad, bias=False)
        self.bn = nn.BatchNorm3d(cout)

    def forward(self, x: Tensor) -> Tensor:
        return F.relu(self.bn(self.conv(x)), inplace=True)


class UNet3dNet(nn.Module):
    """The 3D U-Net: :math:`(B, G, D, h, w)` -> logits :math:`(B, D, h, w)`."""

    def __init__(self, in_channels: int, base: int = 8, downsample_depth: bool = True) -> None:
        super().__init__()
        down = (2 if downsample_depth else 1, 2, 2)
        self.depth_multiple = 8 if downsample_depth else 1
        self.conv0 = ConvBnReLU3d(in_channels, base)
        self.conv1 = ConvBnReLU3d(base, 2 * base, down)
        self.conv2 = ConvBnReLU3d(2 * base, 2 * base)
        self.conv3 = ConvBnReLU3d(2 * base, 4 * base, down)
        self.conv4 = ConvBnReLU3d(4 * base, 4 * base)
        self.conv5 = ConvBnReLU3d(4 * base, 8 * base, down)
        self.conv6 = ConvBnReLU3d(8 * base, 8 * base)
        self.conv7 = DeconvBnReLU3d(8 * base, 4 * base, down)
        self.conv9 = DeconvBnReLU3d(4 * base, 2 * base, down)
        self.conv11 = DeconvBnReLU3d(2 * base, base, down)
        self.prob = nn.Conv3d(base, 1, 3, 1, 1, bias=False)

    def forward(self, cost: Tensor) -> Tensor:
        D = cost.shape[2]
        pad = (-D) % self.depth_multiple
        if pad:
            cost = F.pad(cost, (0, 0, 0, 0, 0, pad))
        x0 = self.conv0(cost)
        x2 = self.conv2(self.conv1(x0))
        x4 = self.conv4(self.conv3(x2))
        y = self.conv6(self.conv5(x4))
        y = x4 + self.conv7(y)
        y = x2 + self.conv9(y)
        y = x0 + self.conv11(y)
        return self.prob(y).squeeze(1)[:, :D]


class UNet3d(Regularizer):
    """3D U-Net with 3x3x3 convolutions at four scales (MVSNet / CasMVSNet CostRegNet)."""

    class Config(ComponentConfig):
        type: Literal["baselines.unet3d"] = "baselines.unet3d"
        base_channels: int = Field(8, ge=1, description="base width b")
        downsample_depth: bool = Field(
            True, description="stride 2 along D as well (D padded to a multiple of 8)"
        )

    #: A narrow instance for the conformance suite (float64 gradcheck).
    test_config: ClassVar[dict[str, Any]] = {"base_channels": 2}

    def __init__(self, config: Config, spec: RegularizerSpec) -> None:
        super().__init__(config, spec)
        self.net = UNet3dNet(spec.cost_channels, config.base_channels, config.downsample_depth)

    @property
    def size_multiple(self) -> int:
        return 8

    def forward(self, cost: Tensor, ctx: StageContext) -> Tensor:
        return self.net(cost)
