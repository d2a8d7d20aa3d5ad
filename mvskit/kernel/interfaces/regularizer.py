"""Regularizer: a cost volume to per-hypothesis logits."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

from torch import Tensor

from mvskit.kernel.interfaces.component import ComponentKind
from mvskit.kernel.interfaces.module import ComponentModule
from mvskit.kernel.records import RegularizerSpec, StageContext


class Regularizer(ComponentModule[RegularizerSpec], ABC):
    """Regularizes one stage's cost volume.

    Construction: ``Regularizer(config, spec)`` with a
    :class:`~mvskit.kernel.records.RegularizerSpec`; ``spec.cost_channels`` is the
    aggregator's declared :attr:`~mvskit.kernel.interfaces.CostAggregator.out_channels`.

    Contract of :meth:`forward`:
        ``cost`` :math:`(B, G, D, h, w)` with ``G = spec.cost_channels``, ``ctx`` ->
        logits :math:`(B, D, h, w)` (the network applies the softmax over D). ``h`` and
        ``w`` must be multiples of :attr:`size_multiple`.
    """

    kind: ClassVar[ComponentKind] = ComponentKind.REGULARIZER

    @property
    def size_multiple(self) -> int:
        """Stage maps must be multiples of this."""
        return 1

    @abstractmethod
    def forward(self, cost: Tensor, ctx: StageContext) -> Tensor: ...
