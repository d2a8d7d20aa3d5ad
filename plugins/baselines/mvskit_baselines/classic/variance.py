"""``baselines.variance``: the MVSNet / CasMVSNet variance cost volume.

For the reference feature ``f`` repeated over the D hypotheses and the S warped source
volumes ``w_i``, the cost is the per-channel variance over all ``V = S + 1`` views,

``cost = (1/V) sum_v (x_v - mean)^2``, ``mean = (f + sum_i w_i) / V``, ``x_0 = f``,

:math:`(B, C, D, h, w)`: one output channel per feature channel, so the regularizer is
sized from the feature extractor. It is computed in two passes (mean first), which is the
same quantity as the one-pass ``E[x^2] - E[x]^2`` of the official implementations without
its cancellation error. Samples that fell outside a source are zeros and take part, as in
those implementations. Every view enters symmetrically, so the volume does not depend on
the order of the sources, and identical views give exactly zero.
"""

from __future__ import annotations

from typing import Literal

from torch import Tensor

from mvskit.kernel.config import ComponentConfig
from mvskit.kernel.interfaces import AggregatedCost, CostAggregator
from mvskit.kernel.records import AggregatorSpec, CostSpec, StageContext
from mvskit.utils.shapes import ShapeChecker


def variance_volume(ref: Tensor, warped: Tensor) -> Tensor:
    """:math:`(B, C, h, w)` and :math:`(B, S, C, D, h, w)` -> :math:`(B, C, D, h, w)`."""
    chk = ShapeChecker()
    chk.check(ref, "ref", ("B", "C", "H", "W"))
    chk.check(warped, "warped", ("B", "S", "C", "D", "H", "W"))
    views = warped.shape[1] + 1
    ref_volume = ref.unsqueeze(2)
    mean = (ref_volume + warped.sum(dim=1)) / views
    total = (ref_volume - mean) ** 2
    for i in range(warped.shape[1]):
        total = total + (warped[:, i] - mean) ** 2
    return total / views


class VarianceAggregation(CostAggregator):
    """Per-channel variance of the reference and warped source features (MVSNet)."""

    class Config(ComponentConfig):
        type: Literal["baselines.variance"] = "baselines.variance"

    def __init__(self, config: Config, spec: AggregatorSpec) -> None:
        super().__init__(config, spec)

    @property
    def out_channels(self) -> int:
        return self.spec.feature_channels

    @property
    def cost_spec(self) -> CostSpec:
        return CostSpec(self.spec.feature_channels, self.spec.num_hypotheses)

    def forward(self, ref: Tensor, warped: Tensor, ctx: StageContext) -> AggregatedCost:
        volume = variance_volume(ref, warped)
        return AggregatedCost(volume=volume, shared=volume)
