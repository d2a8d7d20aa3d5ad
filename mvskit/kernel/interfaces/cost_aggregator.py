"""CostAggregator: warped source features and the reference feature to a cost volume."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

from torch import Tensor

from mvskit.kernel.interfaces.component import ComponentKind
from mvskit.kernel.interfaces.module import ComponentModule
from mvskit.kernel.records import AggregatorSpec, CostSpec, StageContext


@dataclass
class AggregatedCost:
    """What an aggregator returns.

    Attributes:
        volume: :math:`(B, G_{out}, D, h, w)`, the regularizer's input.
        shared: :math:`(B, G, D, h, w)` or ``None``: the matching cost this stage offers to
            later stages (stored as :attr:`StageOutput.cost`, detached), matching
            :attr:`CostAggregator.cost_spec`.
    """

    volume: Tensor
    shared: Tensor | None = None


class CostAggregator(ComponentModule[AggregatorSpec], ABC):
    """Aggregates the views of one stage into a cost volume.

    Construction: ``Aggregator(config, spec)`` with an
    :class:`~mvskit.kernel.records.AggregatorSpec`: ``spec.feature_channels``,
    ``spec.num_hypotheses`` and ``spec.previous_cost`` (what the previous stage's aggregator
    shares, or ``None``).

    Contract of :meth:`forward`:
        ``ref`` :math:`(B, C, h, w)`, ``warped`` :math:`(B, S, C, D, h, w)` (source ``i`` is
        view ``i + 1``), ``ctx`` -> :class:`AggregatedCost` with ``volume`` of
        :attr:`out_channels` channels. The result must not depend on the order of the
        sources (up to float rounding).
    """

    kind: ClassVar[ComponentKind] = ComponentKind.COST_AGGREGATOR

    @property
    @abstractmethod
    def out_channels(self) -> int:
        """Channels of :attr:`AggregatedCost.volume` (the regularizer's input)."""

    @property
    def cost_spec(self) -> CostSpec | None:
        """Shape of :attr:`AggregatedCost.shared`; ``None`` when nothing is shared."""
        return None

    @abstractmethod
    def forward(self, ref: Tensor, warped: Tensor, ctx: StageContext) -> AggregatedCost: ...
