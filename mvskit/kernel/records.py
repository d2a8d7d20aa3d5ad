"""Typed records passed between the pieces of a cascade network.

Conventions (stated once for the whole project, see ``docs/conventions.md``):

- View 0 is the reference; ``S = V - 1`` sources follow in the order the dataset gave.
- ``intrinsics`` are 3x3 pinhole matrices in pixels of the array they belong to; integer
  pixel coordinates are pixel centres.
- ``cam_from_world`` is the 4x4 world-to-camera transform with OpenCV axes (x right, y down,
  z forward). Relative transforms are named ``<to>_from_<from>``.
- Depth is metric z-depth in the dataset unit (DTU: mm).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from functools import cached_property
from typing import Any, ClassVar

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from mvskit.geometry.camera import projection_matrix, relative_pose, relative_projection
from mvskit.utils.shapes import ShapeChecker

#: Shapes of the per-view fields of a sample; a batch puts ``B`` in front of each.
VIEW_FIELD_SHAPES: dict[str, tuple[int | str, ...]] = {
    "images": ("V", 3, "H", "W"),
    "intrinsics": ("V", 3, 3),
    "cam_from_world": ("V", 4, 4),
    "depth_range": (2,),
    "depth": ("H", "W"),
    "mask": ("H", "W"),
}


def check_view_fields(record: Any, lead: tuple[int | str, ...] = ()) -> ShapeChecker:
    """Checks the shape of every field of :data:`VIEW_FIELD_SHAPES` that ``record`` holds
    (``None`` skips one), with ``lead`` dimensions in front; returns the checker, whose
    named sizes (``V``, ``H``, ...) the caller may read."""
    chk = ShapeChecker()
    name = type(record).__name__
    for key, shape in VIEW_FIELD_SHAPES.items():
        value = getattr(record, key)
        if value is not None:
            chk.check(value, f"{name}.{key}", (*lead, *shape))
    return chk


def _map_tensors(obj: Any, fn: Any) -> Any:
    if isinstance(obj, Tensor):
        return fn(obj)
    if isinstance(obj, dict):
        return {k: _map_tensors(v, fn) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return type(obj)(_map_tensors(v, fn) for v in obj)
    return obj


@dataclass
class ViewFields:
    """The per-view fields of :data:`VIEW_FIELD_SHAPES` that a sample
    (:class:`mvskit.data.MVSSample`) and a batch (:class:`MVSBatch`) share, with ``LEAD``
    the axes in front of each (``("B",)`` for a batch)."""

    LEAD: ClassVar[tuple[str, ...]] = ()

    images: Tensor
    """:math:`(V, 3, H, W)` the views' images, the reference first."""
    intrinsics: Tensor
    """:math:`(V, 3, 3)` each view's ``K`` at the image size."""
    cam_from_world: Tensor
    """:math:`(V, 4, 4)` each view's world-to-camera transform."""
    depth_range: Tensor
    """:math:`(2,)` the reference view's near and far depth."""
    depth: Tensor | None = None
    """:math:`(H, W)` the reference view's ground-truth depth, where there is one."""
    mask: Tensor | None = None
    """:math:`(H, W)` where that depth is valid."""

    @property
    def num_views(self) -> int:
        return int(self.images.shape[len(self.LEAD)])

    @property
    def image_size(self) -> tuple[int, int]:
        """``(H, W)`` of the images."""
        return int(self.images.shape[-2]), int(self.images.shape[-1])


@dataclass
class MVSBatch(ViewFields):
    """A batch of multi-view samples.

    Attributes:
        images: :math:`(B, V, 3, H, W)` RGB in [0, 1]; view 0 is the reference.
        intrinsics: :math:`(B, V, 3, 3)` pixel intrinsics at the image resolution (H, W).
        cam_from_world: :math:`(B, V, 4, 4)` world-to-camera transforms.
        depth_range: :math:`(B, 2)` ``[near, far]`` depth of the reference view.
        depth: optional :math:`(B, H, W)` ground-truth z-depth of the reference view.
        mask: optional :math:`(B, H, W)` boolean validity of ``depth``.
        meta: free-form per-batch information (scan names, view ids, ...).
    """

    LEAD: ClassVar[tuple[str, ...]] = ("B",)

    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        chk = check_view_fields(self, self.LEAD)
        if chk["V"] < 2:
            raise ValueError(
                f"MVSBatch needs a reference and at least one source view, got V={chk['V']}"
            )

    @property
    def batch_size(self) -> int:
        return int(self.images.shape[0])

    def to(
        self, device: torch.device | str | None = None, dtype: torch.dtype | None = None
    ) -> MVSBatch:
        """Moves every tensor; ``dtype`` applies to floating-point tensors only."""

        def move(t: Tensor) -> Tensor:
            if dtype is not None and t.is_floating_point():
                return t.to(device=device, dtype=dtype)
            return t.to(device=device)

        values = {f.name: _map_tensors(getattr(self, f.name), move) for f in fields(self)}
        return MVSBatch(**values)

    def select_views(self, order: list[int]) -> MVSBatch:
        """Returns the batch with its sources reordered or subset: ``order`` lists view
        indices and starts with the reference, 0 (``depth_range``, ``depth`` and ``mask``
        describe the reference, so another view cannot take its place)."""
        if not order or order[0] != 0:
            raise ValueError(f"select_views: order must start with view 0, got {order}")
        idx = torch.as_tensor(order, device=self.images.device)
        return replace(
            self,
            images=self.images.index_select(1, idx),
            intrinsics=self.intrinsics.index_select(1, idx),
            cam_from_world=self.cam_from_world.index_select(1, idx),
        )


@dataclass(frozen=True)
class FeatureInfo:
    """What a feature extractor produces at one stage: channels and stride w.r.t. the image."""

    channels: int
    stride: int


@dataclass(frozen=True)
class CostSpec:
    """Shape of a cost volume a stage shares with later stages: :math:`(B, G, D, h, w)`."""

    channels: int
    num_hypotheses: int


@dataclass(frozen=True)
class StageSpec:
    """What every stage component knows at construction: the stage and its features.

    A depth sampler receives exactly this; an aggregator an :class:`AggregatorSpec`, a
    regularizer a :class:`RegularizerSpec` (each built complete, in one step, once the
    components before it in the stage have declared what they produce). ``index`` is for
    messages and naming only: components must not branch on it.

    Attributes:
        index: position of the stage (0 is the coarsest).
        num_stages: stages of the network.
        stride: stage resolution relative to the image.
        feature_channels: channels of the stage's features.
        previous: the complete spec of the previous stage, ``None`` at the first.
    """

    index: int
    num_stages: int
    stride: int
    feature_channels: int
    previous: RegularizerSpec | None = None

    @property
    def is_first(self) -> bool:
        return self.previous is None


@dataclass(frozen=True)
class AggregatorSpec(StageSpec):
    """What a cost aggregator knows: the stage, the sampler's hypothesis count and the cost
    volume the previous stage's aggregator shares (``None`` where it shares none)."""

    num_hypotheses: int = field(kw_only=True)
    previous_cost: CostSpec | None = field(default=None, kw_only=True)


@dataclass(frozen=True)
class RegularizerSpec(AggregatorSpec):
    """What a regularizer knows: everything an aggregator does, plus the channels of the
    cost volume the aggregator declared (``out_channels``)."""

    cost_channels: int = field(kw_only=True)


class SharedModules(nn.ModuleDict):
    """Modules shared across stages, owned by the network under ``shared.<key>``.

    Components declare them (:meth:`~mvskit.kernel.interfaces.Component.shared_modules`);
    assembly builds each key once and components read them at run time from
    :attr:`StageContext.shared`.
    """

    def build(self, key: str, factory: Callable[[], nn.Module]) -> nn.Module:
        """The module under ``key``, built with ``factory`` the first time."""
        if key not in self:
            self[key] = factory()
        return self[key]


@dataclass
class StageOutput:
    """What one cascade stage returns.

    Attributes:
        depth: :math:`(B, h, w)` depth chosen by the depth head.
        confidence: :math:`(B, h, w)` probability of the chosen hypothesis (max over D).
        prob: :math:`(B, D, h, w)` softmax probabilities over hypotheses.
        hypotheses: :math:`(B, D, h, w)` depth hypotheses the stage evaluated.
        extras: component-specific tensors, e.g. a filtered depth.
        cost: :math:`(B, G, D, h, w)` the matching-cost volume the aggregator shares with the
            next stage (detached), or ``None`` when it shares nothing.
        logits: :math:`(B, D, h, w)` regularizer output before the softmax.
    """

    depth: Tensor
    confidence: Tensor
    prob: Tensor
    hypotheses: Tensor
    extras: dict[str, Tensor] = field(default_factory=dict)
    cost: Tensor | None = None
    logits: Tensor | None = None

    @property
    def size(self) -> tuple[int, int]:
        return int(self.depth.shape[-2]), int(self.depth.shape[-1])

    def detached(self) -> StageOutput:
        """A copy whose tensors carry no gradient (what later stages see)."""
        return StageOutput(
            **{f.name: _map_tensors(getattr(self, f.name), Tensor.detach) for f in fields(self)}
        )


@dataclass
class MVSOutput:
    """What a cascade network returns: every stage, plus the final depth at image size.

    Attributes:
        stages: the stage outputs, coarse to fine.
        depth: final depth, the last stage's: :math:`(B, H, W)` (cropped to the input size)
            when the finest stage has stride 1, as every shipped extractor's does.
        confidence: :math:`(B, H, W)` final confidence, upsampled to the input size.
    """

    stages: list[StageOutput]
    depth: Tensor
    confidence: Tensor


@dataclass
class StageContext:
    """Everything a stage component may read about the current stage.

    Attributes:
        index: position of the stage in the cascade (for messages only; never branch on it).
        stride: stage resolution relative to the image.
        intrinsics: :math:`(B, V, 3, 3)` intrinsics scaled to the stage resolution.
        cam_from_world: :math:`(B, V, 4, 4)`.
        depth_range: :math:`(B, 2)` ``[near, far]``.
        images: :math:`(B, V, 3, H, W)` full-resolution images.
        size: ``(h, w)`` of the stage's maps.
        previous: the previous stage's output (detached), ``None`` at the first stage.
        shared: the network's shared modules (:class:`SharedModules`), by key.
    """

    index: int
    stride: int
    intrinsics: Tensor
    cam_from_world: Tensor
    depth_range: Tensor
    images: Tensor
    size: tuple[int, int]
    previous: StageOutput | None = None
    shared: Mapping[str, nn.Module] | nn.ModuleDict = field(default_factory=dict)

    @cached_property
    def proj_src_from_ref(self) -> Tensor:
        """:math:`(B, S, 4, 4)` maps ``(x z, y z, z, 1)`` of a reference pixel at depth z to
        the same for the source: ``P_src @ inverse(P_ref)`` with ``P = [K E_3x4; 0 0 0 1]``."""
        proj = projection_matrix(self.intrinsics, self.cam_from_world)
        return relative_projection(proj[:, :1], proj[:, 1:])

    @cached_property
    def src_from_ref(self) -> Tensor:
        """:math:`(B, S, 4, 4)` metric transforms from the reference camera to each source."""
        return relative_pose(self.cam_from_world[:, :1], self.cam_from_world[:, 1:])

    @cached_property
    def ref_image(self) -> Tensor:
        """:math:`(B, 3, h, w)` reference image at the stage resolution (bilinear,
        ``align_corners=False``, no antialiasing; identity at stride 1)."""
        ref = self.images[:, 0]
        if self.stride == 1:
            return ref
        return F.interpolate(
            ref, scale_factor=1.0 / self.stride, mode="bilinear", align_corners=False
        )

    @property
    def batch_size(self) -> int:
        return int(self.images.shape[0])

    @property
    def num_sources(self) -> int:
        return int(self.images.shape[1]) - 1
