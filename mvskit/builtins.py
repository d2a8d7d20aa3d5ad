"""Core's own plugin: registered through the ``mvskit`` entry point like any other."""

from __future__ import annotations

from mvskit import components, fusion
from mvskit.data.factory import DATASETS
from mvskit.kernel.registry import Register, hookimpl


@hookimpl
def mvskit_register(register: Register) -> None:
    for cls in (
        components.FPN,
        components.GroupCorrelation,
        components.InverseDepthSampler,
        components.LinearDepthSampler,
        components.Reg2d,
        *fusion.FUSERS,
    ):
        register.component(cls)
    for dataset in DATASETS:
        register.dataset(dataset)
