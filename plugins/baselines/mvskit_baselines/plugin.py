"""Registration of the baseline components (entry point ``baselines``)."""

from __future__ import annotations

from importlib import resources

from mvskit.kernel.interfaces import Component
from mvskit.kernel.registry import Register, hookimpl
from mvskit_baselines.classic.smooth_l1 import SmoothL1DepthLoss
from mvskit_baselines.classic.unet3d import UNet3d
from mvskit_baselines.classic.variance import VarianceAggregation
from mvskit_baselines.geomvsnet.aggregator import GeometryAwareAggregation
from mvskit_baselines.geomvsnet.convert import convert_official as convert_geomvsnet
from mvskit_baselines.geomvsnet.dual_fpn import DualFPN
from mvskit_baselines.geomvsnet.loss import GeoMVSNetLoss
from mvskit_baselines.geomvsnet.regularizer import GeoReg2d
from mvskit_baselines.mvster.convert import convert_official as convert_mvster
from mvskit_baselines.mvster.loss import OptimalTransportLoss


@hookimpl
def mvskit_register(register: Register) -> None:
    components: list[type[Component]] = [
        DualFPN,
        GeometryAwareAggregation,
        GeoReg2d,
        GeoMVSNetLoss,
        OptimalTransportLoss,
        VarianceAggregation,
        UNet3d,
        SmoothL1DepthLoss,
    ]
    for component in components:
        register.component(component)
    register.presets(resources.files("mvskit_baselines") / "presets")
    register.converter(
        "mvster-official",
        convert_mvster,
        "official MVSTER checkpoint (JeffWang987/MVSTER, train_mvs4.py), with or without "
        "the monocular branch",
    )
    register.converter(
        "geomvsnet-official",
        convert_geomvsnet,
        "official GeoMVSNet checkpoint (doubleZ0108/GeoMVSNet, train.py)",
    )
