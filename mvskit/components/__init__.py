"""Components that ship with core (registered through core's own entry point)."""

from mvskit.components.fpn import FPN, FPNSettings
from mvskit.components.group_correlation import CorrelationSettings, GroupCorrelation
from mvskit.components.inverse_depth import InverseDepthSampler
from mvskit.components.linear_depth import LinearDepthSampler
from mvskit.components.reg2d import Reg2d

__all__ = [
    "FPN",
    "CorrelationSettings",
    "FPNSettings",
    "GroupCorrelation",
    "InverseDepthSampler",
    "LinearDepthSampler",
    "Reg2d",
]
