"""``mvskit.inverse_depth``: hypotheses uniform in inverse depth (cascade refinement)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field
from torch import Tensor

from mvskit.geometry.hypotheses import inverse_bounds, inverse_refine, inverse_uniform
from mvskit.kernel.interfaces.depth_sampler import DepthSampler
from mvskit.kernel.records import StageContext, StageOutput, StageSpec
from mvskit.kernel.settings import ComponentConfig


class InverseDepthSampler(DepthSampler):
    """Uniform in 1/depth over the range, then +-ratio previous spacings around the winner.

    Depth decreases along D (index 0 is the far end). ``interval_ratio`` of a stage is the
    half-width of its window in units of the previous stage's inverse spacing (official
    ICG-MVSNet / MVSTER configs call it ``depth_inter_r`` and attach it to the previous
    stage); it is unused without a previous stage.
    """

    class Config(ComponentConfig):
        type: Literal["mvskit.inverse_depth"] = "mvskit.inverse_depth"
        num_hypotheses: int = Field(8, ge=2, description="hypotheses D of the stage")
        interval_ratio: float = Field(
            0.5, gt=0, description="half-width of a refinement window, in previous inverse spacings"
        )

    def __init__(self, config: Config, spec: StageSpec) -> None:
        super().__init__(config, spec)
        self.num = config.num_hypotheses
        self.ratio = config.interval_ratio
        if spec.previous is not None and spec.previous.num_hypotheses < 3:
            raise ValueError(
                "refining in inverse depth reads planes 1 and 2 of the previous "
                f"stage, which has {spec.previous.num_hypotheses} hypotheses"
            )

    @property
    def num_hypotheses(self) -> int:
        return self.num

    def bounds(self, previous: StageOutput) -> tuple[Tensor, Tensor]:
        """Inverse-depth window ``(near side, far side)`` at the previous resolution."""
        return inverse_bounds(previous.depth, previous.hypotheses, self.ratio)

    def forward(self, ctx: StageContext) -> Tensor:
        if ctx.previous is None:
            return inverse_uniform(ctx.depth_range[:, 0], ctx.depth_range[:, 1], self.num, ctx.size)
        inv_min, inv_max = self.bounds(ctx.previous)
        return inverse_refine(inv_min, inv_max, self.num, ctx.size)
