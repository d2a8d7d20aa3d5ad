"""``baselines.geo_aggregator``: GeoMVSNet's geometry-aware view aggregation.

With ``fusion`` on, the reference feature is first replaced by the output of the
geometry fusion network (:mod:`.fusion_net`) fed with the reference image at the stage
size (:attr:`StageContext.ref_image`), the previous stage's filtered depth
(``previous.extras.depth_filtered``, upsampled bilinearly with ``align_corners=False``),
the depth range and the reference feature itself. Then the group correlation with softmax
view weights of ``mvskit.group_correlation`` runs unchanged; with fusion off this
component *is* that aggregator. Source features are never fused.

The fusion network is one module shared by every stage instance (state-dict prefix
``shared.geo_fusion.``); each instance uses the tail whose width equals its stage's feature
channels (32, 16 or 8), so no stage index is involved.

After the depth head the component hands on ``depth_filtered``, the stage's depth passed
through :func:`~mvskit_baselines.geomvsnet.filter.frequency_filter` with this stage's
``filter_rho``, which the next stage's fusion (and the GeoMVSNet loss) read.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar, Literal

import torch
import torch.nn.functional as F
from pydantic import Field
from torch import Tensor, nn

from mvskit.components import CorrelationSettings, GroupCorrelation
from mvskit.kernel.interfaces import AggregatedCost, ContextKey, WarpedSources
from mvskit.kernel.records import AggregatorSpec, StageContext, StageOutput
from mvskit.utils import heap
from mvskit_baselines.geomvsnet.filter import frequency_filter
from mvskit_baselines.geomvsnet.fusion_net import GeometryFusion

SHARED_KEY = "geo_fusion"


class GeometryAwareAggregation(GroupCorrelation):
    """Reference-feature fusion with image and previous depth, then group correlation."""

    class Config(CorrelationSettings):
        type: Literal["baselines.geo_aggregator"] = "baselines.geo_aggregator"
        fusion: bool | None = Field(
            None,
            description="fuse the reference feature with the image and the previous "
            "filtered depth; null: wherever a previous stage exists",
        )
        filter_rho: float | None = Field(
            1.0,
            ge=1,
            description="low-pass ratio of the depth_filtered this stage hands on "
            "(1 keeps the whole spectrum); null: hand on none",
        )
        fusion_tail: int | None = Field(
            None,
            ge=0,
            lt=len(GeometryFusion.tail_channels),
            description="which output tail of the shared geometry-fusion network this "
            f"stage uses (tails give {GeometryFusion.tail_channels} channels); null: by "
            "the stage's stride, as the official network: stride 4 -> 0, 2 -> 1, 1 -> 2",
        )

    test_config: ClassVar[dict[str, Any]] = {
        "fusion": [False, True, True, True],
        "filter_rho": [9.0, 4.0, 2.0, 1.0],
    }

    def __init__(self, config: Config, spec: AggregatorSpec) -> None:
        super().__init__(config, spec)
        self.fuses = config.fusion if config.fusion is not None else not spec.is_first
        self.rho = config.filter_rho
        if not self.fuses or spec.is_first:
            return  # at the first stage, assembly reports the missing previous stage
        self.tail = config.fusion_tail if config.fusion_tail is not None else _tail(spec.stride)
        width = GeometryFusion.tail_channels[self.tail]
        if width != spec.feature_channels:
            raise ValueError(
                f"fusion_tail {self.tail} of the geometry fusion produces {width} channels, "
                f"but model.feature gives {spec.feature_channels} channels at this stage "
                f"(stride {spec.stride}); choose the tail with fusion_tail (tails give "
                f"{GeometryFusion.tail_channels} channels), a feature extractor whose "
                f"widths match (e.g. base_channels 8), or fusion: false here"
            )

    @property
    def requires(self) -> frozenset[ContextKey]:
        return frozenset({ContextKey.extra("depth_filtered")}) if self.fuses else frozenset()

    @property
    def provides(self) -> frozenset[str]:
        return frozenset({"depth_filtered"}) if self.rho is not None else frozenset()

    def shared_modules(self) -> dict[str, Callable[[], nn.Module]]:
        """One geometry-fusion network for every stage that fuses (``shared.geo_fusion``)."""
        return {SHARED_KEY: GeometryFusion} if self.fuses else {}

    def previous_depth(self, ctx: StageContext, size: tuple[int, int]) -> Tensor:
        """The previous filtered depth upsampled to ``size``: :math:`(B, 1, h, w)`."""
        if ctx.previous is None or "depth_filtered" not in ctx.previous.extras:
            raise ValueError(
                f"{self.component_name()} (stage {ctx.index + 1}) fuses with the previous "
                f"stage's extras['depth_filtered'], which the previous stage output lacks"
            )
        previous = ctx.previous.extras["depth_filtered"].unsqueeze(1)
        return F.interpolate(previous, size=size, mode="bilinear", align_corners=False)

    def fuse(self, ref: Tensor, ctx: StageContext) -> Tensor:
        """The fused reference feature :math:`(B, C, h, w)`."""
        depth = self.previous_depth(ctx, (ref.shape[-2], ref.shape[-1])).to(ref.dtype)
        fusion = ctx.shared[SHARED_KEY]
        return fusion(ctx.ref_image.to(ref.dtype), depth, ctx.depth_range, ref, self.tail)

    #: the sources are read by :meth:`correlate` only, one at a time in inference
    streams_sources = True

    def forward(
        self, ref: Tensor, warped: Tensor | WarpedSources, ctx: StageContext
    ) -> AggregatedCost:
        if self.fuses:
            ref = self.fuse(ref, ctx)
            if ref.device.type == "cpu" and not torch.is_grad_enabled():
                # the fusion network's freed maps, before the correlation's volumes
                heap.release()
        fused = self.correlate(ref, warped)
        return AggregatedCost(volume=fused, shared=fused)

    def stage_extras(self, output: StageOutput, ctx: StageContext) -> dict[str, Tensor]:
        if self.rho is None:
            return {}
        return {"depth_filtered": frequency_filter(output.depth.detach(), self.rho)}


#: The official network's choice of tail per stride (stage 2 at stride 4 takes tail 0).
OFFICIAL_TAILS = {4: 0, 2: 1, 1: 2}


def _tail(stride: int) -> int:
    if stride not in OFFICIAL_TAILS:
        raise ValueError(
            f"no default fusion_tail for stride {stride} (the official network fuses at "
            f"strides {sorted(OFFICIAL_TAILS, reverse=True)}); set fusion_tail for this stage"
        )
    return OFFICIAL_TAILS[stride]
