"""Registration of the ICG-MVSNet components (entry point ``icg``)."""

from __future__ import annotations

from importlib import resources

from mvskit.kernel.registry import Register, hookimpl
from mvskit_icg.convert import convert_official
from mvskit_icg.cva import CrossViewAggregation
from mvskit_icg.ivf_fpn import IntraViewFusionFPN
from mvskit_icg.loss import HypothesisCrossEntropy


@hookimpl
def mvskit_register(register: Register) -> None:
    register.component(IntraViewFusionFPN)
    register.component(CrossViewAggregation)
    register.component(HypothesisCrossEntropy)
    register.presets(resources.files("mvskit_icg") / "presets")
    register.comparisons(resources.files(__package__) / "comparisons", demo="icg_table2")
    register.converter(
        "icg-official",
        convert_official,
        "official ICG-MVSNet checkpoint (YuhsiHu/ICG-MVSNet, train_dtu.py)",
    )
