"""``mvskit.dynamic_dtu``: ICG-MVSNet's dynamic-consistency fusion on DTU."""

from __future__ import annotations

from typing import Literal

import torch
from pydantic import Field
from torch import Tensor

from mvskit.fusion.dynamic import DynamicFuser, DynamicSettings
from mvskit.kernel.interfaces.fuser import FusionView


class DynamicDTUFuser(DynamicFuser):
    """Dynamic consistency with the logarithmic relative schedule (ICG-MVSNet, DTU).

    Photometric pass: final-stage confidence > ``conf`` (0.55 in the official DTU test,
    0.50 after fine-tuning). Levels 1..10 with ``i / 2`` pixels and
    ``log10(max(i, 1.05)) / 1000`` relative depth; a pixel passes when ``i`` sources agree
    at some level ``i``. The fused depth is the mean of the reference and the sources
    consistent at level 10, except where confidence > ``keep_confident`` (0.75), where the
    raw reference depth is kept.
    """

    class Config(DynamicSettings):
        type: Literal["mvskit.dynamic_dtu"] = "mvskit.dynamic_dtu"
        keep_confident: float | None = Field(
            0.75, description="keep the raw reference depth where confidence > this (None: never)"
        )

    config: Config
    schedule = "log"

    def confidence(self, view: FusionView, where: str) -> Tensor:
        return view.confidence

    def keep_reference_depth(self, view: FusionView, confidence: Tensor) -> Tensor | None:
        if self.config.keep_confident is None:
            return None
        limit = torch.tensor(self.config.keep_confident, dtype=torch.float32)
        return confidence > limit.to(confidence.device)
