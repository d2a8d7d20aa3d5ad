"""``mvskit.group_correlation``: group-wise correlation with softmax view weighting."""

from __future__ import annotations

from typing import Literal

from pydantic import Field
from torch import Tensor

from mvskit.kernel.interfaces.cost_aggregator import (
    AggregatedCost,
    CostAggregator,
    WarpedSources,
)
from mvskit.kernel.records import AggregatorSpec, CostSpec, StageContext
from mvskit.kernel.settings import ComponentConfig
from mvskit.nn.correlation import (
    group_correlation,
    softmax_view_weights,
    streamed_view_mean,
    weighted_view_mean,
)


class CorrelationSettings(ComponentConfig):
    """The settings of group correlation with softmax view weights; the config of every
    aggregator built on :class:`GroupCorrelation` extends it."""

    groups: int = Field(8, ge=1, description="correlation groups G (must divide C)")
    temperature: float = Field(2.0, gt=0, description="view-weight softmax temperature")


class GroupCorrelation(CostAggregator):
    """MVSTER's epipolar attention: group correlation, softmax view weights, weighted mean."""

    class Config(CorrelationSettings):
        type: Literal["mvskit.group_correlation"] = "mvskit.group_correlation"

    def __init__(self, config: CorrelationSettings, spec: AggregatorSpec) -> None:
        super().__init__(config, spec)
        if spec.feature_channels % config.groups:
            raise ValueError(
                f"groups={config.groups} does not divide the "
                f"{spec.feature_channels} feature channels of this stage"
            )
        self.groups = config.groups
        self.temperature = config.temperature

    @property
    def out_channels(self) -> int:
        return self.groups

    @property
    def cost_spec(self) -> CostSpec:
        return CostSpec(self.groups, self.spec.num_hypotheses)

    streams_sources = True

    def correlate(self, ref: Tensor, warped: Tensor | WarpedSources) -> Tensor:
        """The view-aggregated correlation :math:`(B, G, D, h, w)`, from all sources at
        once or (inference) visited one at a time."""
        if not isinstance(warped, Tensor):
            return streamed_view_mean(ref, warped, self.groups, self.temperature)
        cor = group_correlation(ref, warped, self.groups)
        weights = softmax_view_weights(cor, self.temperature, ref.shape[1])
        return weighted_view_mean(cor, weights)

    def forward(
        self, ref: Tensor, warped: Tensor | WarpedSources, ctx: StageContext
    ) -> AggregatedCost:
        fused = self.correlate(ref, warped)
        return AggregatedCost(volume=fused, shared=fused)
