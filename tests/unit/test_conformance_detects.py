"""The conformance checks fail for components that break their contracts: one broken
component per check, each caught by the check it breaks."""

from __future__ import annotations

from typing import Literal, NamedTuple

import pytest
import torch

from mvskit.components import CorrelationSettings, GroupCorrelation, InverseDepthSampler, Reg2d
from mvskit.geometry.hypotheses import inverse_uniform
from mvskit.kernel.config import ComponentConfig
from mvskit.kernel.interfaces import AggregatedCost
from mvskit.kernel.registry import Registry
from mvskit.testing import conformance
from tests.unit.helpers import registry_with


class _SamplerSettings(ComponentConfig):
    num_hypotheses: int = 4
    interval_ratio: float = 0.5


class OrderDependent(GroupCorrelation):
    """Weights sources by their position."""

    class Config(CorrelationSettings):
        type: Literal["broken.order"] = "broken.order"

    def forward(self, ref, warped, ctx):
        ramp = torch.arange(1, warped.shape[1] + 1, dtype=warped.dtype).view(1, -1, 1, 1, 1, 1)
        fused = self.correlate(ref, warped * ramp)
        return AggregatedCost(fused, fused)


class StreamsWrongly(GroupCorrelation):
    """Claims to take its sources one at a time, then reads only the first of them."""

    class Config(CorrelationSettings):
        type: Literal["broken.stream"] = "broken.stream"

    streams_sources = True

    def forward(self, ref, warped, ctx):
        if not isinstance(warped, torch.Tensor):
            warped = next(iter(warped))
        fused = self.correlate(ref, warped)
        return AggregatedCost(fused, fused)


class WrongChannels(GroupCorrelation):
    """Declares more channels than it produces."""

    class Config(CorrelationSettings):
        type: Literal["broken.channels"] = "broken.channels"

    @property
    def out_channels(self) -> int:
        return self.groups + 1


class IgnoresSources(GroupCorrelation):
    """A cost from the reference alone."""

    class Config(CorrelationSettings):
        type: Literal["broken.blind"] = "broken.blind"

    def forward(self, ref, warped, ctx):
        cost = self.correlate(ref, ref[:, None, :, None].expand_as(warped))
        return AggregatedCost(cost, cost)


class GradPathDiffers(GroupCorrelation):
    """Scales its cost when autograd is on."""

    class Config(CorrelationSettings):
        type: Literal["broken.gradpath"] = "broken.gradpath"

    def forward(self, ref, warped, ctx):
        cost = self.correlate(ref, warped)
        if torch.is_grad_enabled():
            cost = cost * 1.01
        return AggregatedCost(cost, cost)


class Shuffled(InverseDepthSampler):
    """Returns hypotheses in no particular order."""

    class Config(_SamplerSettings):
        type: Literal["broken.shuffled"] = "broken.shuffled"

    def forward(self, ctx):
        hyp = super().forward(ctx)
        return hyp[:, [1, 0, *range(2, hyp.shape[1])]]


class _FirstStageBroken(InverseDepthSampler):
    """Refines as the inverse-depth sampler does; its first-stage planes are ``first(ctx)``."""

    def forward(self, ctx):
        return self.first(ctx) if ctx.previous is None else super().forward(ctx)

    def first(self, ctx):
        raise NotImplementedError


class BatchCoupled(_FirstStageBroken):
    """Samples every item of the batch over the widest range of the batch."""

    class Config(_SamplerSettings):
        type: Literal["broken.coupled"] = "broken.coupled"

    def first(self, ctx):
        near = ctx.depth_range[:, 0].min().expand(ctx.batch_size)
        far = ctx.depth_range[:, 1].max().expand(ctx.batch_size)
        return inverse_uniform(near, far, self.num, ctx.size)


class CellCentres(_FirstStageBroken):
    """First-stage planes at the centres of D cells of the range, not at its ends."""

    class Config(_SamplerSettings):
        type: Literal["broken.centres"] = "broken.centres"

    def first(self, ctx):
        near, far = ctx.depth_range[:, 0], ctx.depth_range[:, 1]
        t = (torch.arange(self.num, dtype=near.dtype) + 0.5) / self.num
        planes = far[:, None] + (near - far)[:, None] * t
        return planes[:, :, None, None].expand(-1, -1, *ctx.size).contiguous()


class KnowsWhereItIs(Reg2d):
    """Logits with a small ramp along the image rows added: not translation-equivariant."""

    class Config(ComponentConfig):
        type: Literal["broken.ramp"] = "broken.ramp"
        base_channels: int = 4

    def forward(self, cost, ctx):
        logits = super().forward(cost, ctx)
        ramp = torch.arange(logits.shape[-1], dtype=logits.dtype) / logits.shape[-1]
        return logits + 1e-3 * ramp


BROKEN = (
    OrderDependent,
    StreamsWrongly,
    WrongChannels,
    IgnoresSources,
    GradPathDiffers,
    Shuffled,
    BatchCoupled,
    CellCentres,
    KnowsWhereItIs,
)


class Case(NamedTuple):
    """A broken component, the check that catches it with an error matching ``match``, and
    a check it passes (None: none shown)."""

    component: str
    check: str
    match: str
    passes: str | None = None
    error: type[Exception] = AssertionError


CAUGHT = {
    "order dependence": Case("broken.order", "check_source_permutation", "source order"),
    # the whole warped tensor gives the right result: only the streamed inference path errs
    "a wrong streamed path": Case(
        "broken.stream",
        "check_streamed_sources",
        "differs when the sources come one at a time",
        passes="check_source_permutation",
    ),
    # a wrong declaration may surface as any error of assembly
    "wrong declared channels": Case(
        "broken.channels", "check_contract", "channels", None, Exception
    ),
    # it is source-order invariant, so only the response check can see it
    "an aggregator blind to its sources": Case(
        "broken.blind",
        "check_responds_to_sources",
        "does not change when a source moves",
        passes="check_source_permutation",
    ),
    "a different autograd path": Case(
        "broken.gradpath", "check_grad_paths", "differs with autograd on"
    ),
    "non-monotonic hypotheses": Case("broken.shuffled", "check_hypotheses", "monotonic"),
    "batch coupling": Case(
        "broken.coupled", "check_batch_independence", "of sample 0 depend on sample 1"
    ),
    "first-stage planes off the range ends": Case(
        "broken.centres", "check_hypotheses", "near and far"
    ),
    "a regularizer that reads the pixel position": Case(
        "broken.ramp",
        "check_translation_equivariance",
        "does not shift the logits",
        passes="check_contract",
    ),
}


@pytest.fixture
def broken_registry() -> Registry:
    return registry_with("broken", *BROKEN)


@pytest.mark.parametrize("case", CAUGHT.values(), ids=CAUGHT)
def test_a_broken_component_is_caught(broken_registry: Registry, case: Case) -> None:
    if case.passes is not None:
        getattr(conformance, case.passes)(case.component, broken_registry)
    with pytest.raises(case.error, match=case.match):
        getattr(conformance, case.check)(case.component, broken_registry)
