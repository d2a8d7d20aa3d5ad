"""``mvskit.linear_depth``: hypotheses uniform in depth (CasMVSNet-style refinement)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field
from torch import Tensor

from mvskit.geometry.hypotheses import linear_refine, linear_uniform
from mvskit.kernel.interfaces.depth_sampler import DepthSampler
from mvskit.kernel.records import StageContext, StageSpec
from mvskit.kernel.settings import ComponentConfig


class LinearDepthSampler(DepthSampler):
    """Uniform in depth over the range, then +-ratio previous spacings around the winner.

    Depth increases along D (index 0 is the near end). Refinement windows are shifted to
    stay above ``min_depth_fraction`` times the near bound, so depths stay positive.
    """

    class Config(ComponentConfig):
        type: Literal["mvskit.linear_depth"] = "mvskit.linear_depth"
        num_hypotheses: int = Field(8, ge=2, description="hypotheses D of the stage")
        interval_ratio: float = Field(
            0.5, gt=0, description="half-width of a refinement window, in previous depth spacings"
        )
        min_depth_fraction: float = Field(
            0.5, gt=0, le=1, description="refinements stay above this fraction of the near bound"
        )

    def __init__(self, config: Config, spec: StageSpec) -> None:
        super().__init__(config, spec)
        self.num = config.num_hypotheses
        self.ratio = config.interval_ratio
        self.min_fraction = config.min_depth_fraction

    @property
    def num_hypotheses(self) -> int:
        return self.num

    def forward(self, ctx: StageContext) -> Tensor:
        near, far = ctx.depth_range[:, 0], ctx.depth_range[:, 1]
        if ctx.previous is None:
            return linear_uniform(near, far, self.num, ctx.size)
        floor = (near * self.min_fraction).view(-1, 1, 1)  # per sample
        return linear_refine(
            ctx.previous.depth, ctx.previous.hypotheses, self.ratio, self.num, ctx.size, floor
        )
