"""``mvskit.reg2d``: the MVSTER / ICG-MVSNet cost regularizer."""

from __future__ import annotations

from typing import Literal

from pydantic import Field
from torch import Tensor

from mvskit.kernel.interfaces.regularizer import Regularizer
from mvskit.kernel.records import RegularizerSpec, StageContext
from mvskit.kernel.settings import ComponentConfig
from mvskit.nn.reg2d import Reg2d as Reg2dNet


class Reg2d(Regularizer):
    """U-Net with (1,3,3) strided layers and 3x3x3 depth mixing (see mvskit.nn.reg2d)."""

    class Config(ComponentConfig):
        type: Literal["mvskit.reg2d"] = "mvskit.reg2d"
        base_channels: int = Field(8, ge=1, description="base width b")

    def __init__(self, config: Config, spec: RegularizerSpec) -> None:
        super().__init__(config, spec)
        self.net = Reg2dNet(spec.cost_channels, config.base_channels)

    @property
    def size_multiple(self) -> int:
        return Reg2dNet.size_multiple

    def forward(self, cost: Tensor, ctx: StageContext) -> Tensor:
        return self.net(cost)
