"""Losses that are weighted sums of per-stage terms, each against the ground truth at that
stage's pixels (``mvskit.losses.targets``): the base of the ICG, MVSTER, GeoMVSNet and
classic losses, and of third-party ones."""

from __future__ import annotations

from abc import abstractmethod

from pydantic import Field
from torch import Tensor

from mvskit.kernel.config import ComponentConfig
from mvskit.kernel.interfaces import Loss, LossOutput
from mvskit.kernel.records import MVSBatch, MVSOutput, StageOutput
from mvskit.losses.targets import StageTarget, stage_target


class StageLossConfig(ComponentConfig):
    """Settings every :class:`StageLoss` has."""

    stage_weights: list[float] | float = Field(
        1.0, description="weight of each stage's term (one value, or one per stage)"
    )


class StageLoss(Loss):
    """``total = sum_s w_s * term_s``. Subclasses implement :meth:`stage_term`; their
    ``Config`` derives from :class:`StageLossConfig`."""

    def __init__(self, config: StageLossConfig, num_stages: int) -> None:
        super().__init__(config, num_stages)
        weights = config.stage_weights
        if isinstance(weights, list):
            if len(weights) != num_stages:
                raise ValueError(
                    f"{config.type}: stage_weights has {len(weights)} values for a network "
                    f"with {num_stages} stages ({weights!r})"
                )
            self.weights = [float(w) for w in weights]
        else:
            self.weights = [float(weights)] * num_stages

    @abstractmethod
    def stage_term(
        self, s: int, stage: StageOutput, target: StageTarget, batch: MVSBatch
    ) -> tuple[Tensor, dict[str, Tensor]]:
        """``(term, logged parts)`` of stage ``s`` (1-based, for names and messages)."""

    def forward(self, output: MVSOutput, batch: MVSBatch) -> LossOutput:
        if len(output.stages) != self.num_stages:
            raise ValueError(
                f"{self.component_name()} was built for {self.num_stages} stages, "
                f"the output has {len(output.stages)}"
            )
        total: Tensor | None = None
        terms: dict[str, Tensor] = {}
        for s, (stage, weight) in enumerate(zip(output.stages, self.weights), start=1):
            term, parts = self.stage_term(s, stage, stage_target(batch, stage), batch)
            terms |= parts
            total = weight * term if total is None else total + weight * term
        assert total is not None
        return LossOutput(total=total, terms=terms)
