"""``mvskit.pcd``: fixed-threshold geometric fusion (MVSNet / MVSTER / GeoMVSNet "pcd")."""

from __future__ import annotations

from typing import ClassVar, Literal

from pydantic import Field
from torch import Tensor

from mvskit.fusion.base import ConsistencyFuser, FuserSettings
from mvskit.fusion.consistency import ConsistencyLevels
from mvskit.kernel.interfaces.fuser import FusionView


class PcdFuser(ConsistencyFuser):
    """Fixed-threshold geometric consistency (MVSNet / MVSTER / GeoMVSNet "pcd").

    One level: a source agrees when the reprojection error is below ``pixel_error``
    (1 px) and the relative depth error below ``relative_error`` (0.01); a pixel passes
    with at least ``min_views`` agreeing sources and confidence > ``conf``. Defaults are
    the GeoMVSNet / MVSTER DTU scripts' (``--thres_view 4 --conf 0.5``). The fused depth
    averages the reference with the agreeing sources.
    """

    class Config(FuserSettings):
        type: Literal["mvskit.pcd"] = "mvskit.pcd"
        conf: float = Field(0.5, description="photometric pass: confidence > conf")
        min_views: int = Field(4, ge=0, description="agreeing sources needed (thres_view)")
        pixel_error: float = Field(1.0, gt=0, description="reprojection error bound (px)")
        relative_error: float = Field(0.01, gt=0, description="relative depth error bound")

    config: Config
    zero_z: ClassVar[float | None] = None  # the scripts divide by a zero z as it is

    def levels(self, num_sources: int) -> ConsistencyLevels:
        c = self.config
        return ConsistencyLevels((c.pixel_error,), (c.relative_error,), (c.min_views,))

    def confidence(self, view: FusionView, where: str) -> Tensor:
        return view.confidence

    def confidence_threshold(self) -> float:
        return self.config.conf
