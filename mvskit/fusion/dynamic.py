"""Dynamic-consistency fusion (D2HC-RMVSNet's rule as ICG-MVSNet uses it).

Convention: see :mod:`mvskit.fusion.consistency`. Levels ``i = start..end``: a source is
consistent at level ``i`` when ``err_c < i * dist_base`` and ``err_d < r(i)``, with
``r(i) = log10(max(i, 1.05)) * rel_diff_base`` (DTU) or ``i * rel_diff_base`` (Tanks and
Temples); a pixel passes when at some level ``i`` at least ``i`` sources are consistent.
The fused depth averages the reference depth with the sources consistent at level
``end`` (the loosest).
"""

from __future__ import annotations

import math
from typing import ClassVar, Literal

from pydantic import Field, model_validator

from mvskit.fusion.base import ConsistencyFuser, FuserSettings
from mvskit.fusion.consistency import ConsistencyLevels


class DynamicSettings(FuserSettings):
    """Settings of the dynamic-consistency fusers."""

    conf: float = Field(0.55, description="photometric pass: confidence > conf")
    start_level: int = Field(1, ge=1, description="first level i (official s)")
    end_level: int = Field(10, ge=1, description="last level i (official e - 1)")
    dist_base: float = Field(0.5, gt=0, description="pixel threshold per level: i * dist_base")
    rel_diff_base: float = Field(0.001, gt=0, description="relative-depth threshold scale")

    @model_validator(mode="after")
    def _check_levels(self) -> DynamicSettings:
        if self.end_level < self.start_level:
            raise ValueError(
                f"end_level ({self.end_level}) must not be below start_level ({self.start_level})"
            )
        return self


def dynamic_levels(
    start: int, end: int, dist_base: float, rel_diff_base: float, schedule: Literal["log", "linear"]
) -> ConsistencyLevels:
    """The levels ``i = start..end`` with the official threshold expressions."""
    steps = range(start, end + 1)
    if schedule == "log":
        rel = tuple(math.log(max(i, 1.05), 10) * rel_diff_base for i in steps)
    else:
        rel = tuple(i * rel_diff_base for i in steps)
    return ConsistencyLevels(
        pixel=tuple(i * dist_base for i in steps), relative=rel, min_views=tuple(steps)
    )


class DynamicFuser(ConsistencyFuser):
    """Base of the dynamic fusers: levels from :func:`dynamic_levels`."""

    config: DynamicSettings
    schedule: ClassVar[Literal["log", "linear"]] = "log"

    def levels(self, num_sources: int) -> ConsistencyLevels:
        c = self.config
        return dynamic_levels(
            c.start_level, c.end_level, c.dist_base, c.rel_diff_base, self.schedule
        )

    def confidence_threshold(self) -> float:
        return self.config.conf
