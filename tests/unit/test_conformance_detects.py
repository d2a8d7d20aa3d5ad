"""The conformance checks fail for components that break their contracts."""

from __future__ import annotations

from typing import Literal

import pytest
import torch

from mvskit.components import GroupCorrelation, InverseDepthSampler
from mvskit.geometry.hypotheses import inverse_uniform
from mvskit.kernel.config import ComponentConfig
from mvskit.kernel.interfaces import AggregatedCost
from mvskit.kernel.registry import Registry
from mvskit.testing import conformance
from tests.unit.helpers import registry_with


class _CorrelationSettings(ComponentConfig):
    groups: int = 8
    temperature: float = 2.0


class _SamplerSettings(ComponentConfig):
    num_hypotheses: int = 4
    interval_ratio: float = 0.5


class OrderDependent(GroupCorrelation):
    """Weights sources by their position."""

    class Config(_CorrelationSettings):
        type: Literal["broken.order"] = "broken.order"

    def forward(self, ref, warped, ctx):
        ramp = torch.arange(1, warped.shape[1] + 1, dtype=warped.dtype).view(1, -1, 1, 1, 1, 1)
        fused = self.correlate(ref, warped * ramp)
        return AggregatedCost(fused, fused)


class WrongChannels(GroupCorrelation):
    """Declares more channels than it produces."""

    class Config(_CorrelationSettings):
        type: Literal["broken.channels"] = "broken.channels"

    @property
    def out_channels(self) -> int:
        return self.groups + 1


class Shuffled(InverseDepthSampler):
    """Returns hypotheses in no particular order."""

    class Config(_SamplerSettings):
        type: Literal["broken.shuffled"] = "broken.shuffled"

    def forward(self, ctx):
        hyp = super().forward(ctx)
        return hyp[:, [1, 0, *range(2, hyp.shape[1])]]


class BatchCoupled(InverseDepthSampler):
    """Samples every item of the batch over the widest range of the batch."""

    class Config(_SamplerSettings):
        type: Literal["broken.coupled"] = "broken.coupled"

    def forward(self, ctx):
        if ctx.previous is not None:
            return super().forward(ctx)
        near = ctx.depth_range[:, 0].min().expand(ctx.batch_size)
        far = ctx.depth_range[:, 1].max().expand(ctx.batch_size)
        return inverse_uniform(near, far, self.num, ctx.size)


@pytest.fixture
def broken_registry() -> Registry:
    return registry_with("broken", OrderDependent, WrongChannels, Shuffled, BatchCoupled)


def test_order_dependence_is_caught(broken_registry: Registry) -> None:
    with pytest.raises(AssertionError, match="source order"):
        conformance.check_source_permutation("broken.order", broken_registry)


def test_wrong_declared_channels_are_caught(broken_registry: Registry) -> None:
    with pytest.raises(Exception, match="channels"):
        conformance.check_contract("broken.channels", broken_registry)


def test_non_monotonic_hypotheses_are_caught(broken_registry: Registry) -> None:
    with pytest.raises(AssertionError, match="monotonic"):
        conformance.check_hypotheses("broken.shuffled", broken_registry)


def test_batch_coupling_is_caught(broken_registry: Registry) -> None:
    with pytest.raises(AssertionError, match="of sample 0 depend on sample 1"):
        conformance.check_batch_independence("broken.coupled", broken_registry)
