"""Loss: a network's output and the batch's ground truth to a scalar objective."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import ClassVar

from torch import Tensor

from mvskit.kernel.interfaces.component import ComponentKind
from mvskit.kernel.interfaces.module import StagesModule
from mvskit.kernel.records import MVSBatch, MVSOutput


@dataclass
class LossOutput:
    """``total`` is the scalar to minimise; ``terms`` holds named parts for logging
    (e.g. one per stage)."""

    total: Tensor
    terms: dict[str, Tensor] = field(default_factory=dict)


class Loss(StagesModule, ABC):
    """Training objective. Construction: ``Loss(config, num_stages)``.

    Contract of :meth:`forward`: ``output`` of a network with ``num_stages`` stages and the
    ``batch`` it ran on (with ``depth`` and ``mask``) -> :class:`LossOutput`. Per-stage
    ground truth is the full-resolution map sampled at the stage's pixels (pixel ``i`` of a
    stride-``s`` map is image pixel ``s i``).
    """

    kind: ClassVar[ComponentKind] = ComponentKind.LOSS

    @abstractmethod
    def forward(self, output: MVSOutput, batch: MVSBatch) -> LossOutput: ...
