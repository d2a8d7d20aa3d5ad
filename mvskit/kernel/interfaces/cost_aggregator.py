"""CostAggregator: warped source features and the reference feature to a cost volume."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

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


class WarpedSources(Protocol):
    """The warped sources of a stage, handed over one at a time: each step of the iteration
    warps the next source, :math:`(B, 1, C, D, h, w)`, in source order; ``len`` is ``S``.
    What an aggregator with :attr:`CostAggregator.streams_sources` may get in inference."""

    def __iter__(self) -> Iterator[Tensor]: ...

    def __len__(self) -> int: ...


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

    An aggregator whose class sets :attr:`streams_sources` also takes, without autograd,
    :class:`WarpedSources` as ``warped``: it visits each source once, in order, so that one
    source's warped volume is alive at a time instead of all ``S``; it must give the same
    result as from the whole tensor (the conformance suite checks it bit for bit).
    """

    kind: ClassVar[ComponentKind] = ComponentKind.COST_AGGREGATOR
    #: whether :meth:`forward` accepts :class:`WarpedSources` in inference; a subclass that
    #: defines its own ``forward`` does not inherit it (it may use ``warped`` as a tensor)
    streams_sources: ClassVar[bool] = False

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "forward" in cls.__dict__ and "streams_sources" not in cls.__dict__:
            cls.streams_sources = False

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
