"""DepthSampler: the depth hypotheses a stage evaluates."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

from torch import Tensor

from mvskit.kernel.interfaces.component import ComponentKind
from mvskit.kernel.interfaces.module import ComponentModule
from mvskit.kernel.records import StageContext, StageSpec


class DepthSampler(ComponentModule[StageSpec], ABC):
    """Produces the hypotheses of one stage.

    Construction: ``Sampler(config, spec)`` with the stage's :class:`StageSpec`.

    Contract of :meth:`forward`:
        ``ctx`` -> :math:`(B, D, h, w)` depths with ``(h, w) = ctx.size`` and
        ``D = num_hypotheses``, strictly monotonic along D at every pixel. Without a
        previous stage (``ctx.previous is None``) every value lies inside
        ``ctx.depth_range``; refinements around a previous stage may leave it.
    """

    kind: ClassVar[ComponentKind] = ComponentKind.DEPTH_SAMPLER

    @property
    @abstractmethod
    def num_hypotheses(self) -> int: ...

    @abstractmethod
    def forward(self, ctx: StageContext) -> Tensor: ...
