"""The behaviour checks of the conformance suite fail for components that break them, and
no check is offered for a kind it does not apply to."""

from __future__ import annotations

from typing import Literal

import pytest
import torch

from mvskit.components import GroupCorrelation, InverseDepthSampler, Reg2d
from mvskit.kernel.config import ComponentConfig
from mvskit.kernel.interfaces import AggregatedCost
from mvskit.kernel.registry import Registry, hookimpl
from mvskit.kernel.slots import SLOTS
from mvskit.testing import conformance


class IgnoresSources(GroupCorrelation):
    """A cost from the reference alone."""

    class Config(ComponentConfig):
        type: Literal["broken.blind"] = "broken.blind"
        groups: int = 8
        temperature: float = 2.0

    def forward(self, ref, warped, ctx):
        cost = self.correlate(ref, ref[:, None, :, None].expand_as(warped))
        return AggregatedCost(cost, cost)


class GradPathDiffers(GroupCorrelation):
    """Scales its cost when autograd is on."""

    class Config(ComponentConfig):
        type: Literal["broken.gradpath"] = "broken.gradpath"
        groups: int = 8
        temperature: float = 2.0

    def forward(self, ref, warped, ctx):
        cost = self.correlate(ref, warped)
        if torch.is_grad_enabled():
            cost = cost * 1.01
        return AggregatedCost(cost, cost)


class CellCentres(InverseDepthSampler):
    """First-stage planes at the centres of D cells of the range, not at its ends."""

    class Config(ComponentConfig):
        type: Literal["broken.centres"] = "broken.centres"
        num_hypotheses: int = 4
        interval_ratio: float = 0.5

    def forward(self, ctx):
        if ctx.previous is not None:
            return super().forward(ctx)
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


@pytest.fixture
def broken_registry() -> Registry:
    reg = Registry.from_entry_points(strict=True, disable="")

    class Plugin:
        @hookimpl
        def mvskit_register(self, register):
            for cls in (IgnoresSources, GradPathDiffers, CellCentres, KnowsWhereItIs):
                register.component(cls)

    reg.add_plugin(Plugin(), "broken")
    return reg


def test_an_aggregator_blind_to_its_sources_is_caught(broken_registry: Registry) -> None:
    # it is source-order invariant, so only the response check can see it
    conformance.check_source_permutation("broken.blind", broken_registry)
    with pytest.raises(AssertionError, match="does not change when a source moves"):
        conformance.check_responds_to_sources("broken.blind", broken_registry)


def test_a_different_autograd_path_is_caught(broken_registry: Registry) -> None:
    with pytest.raises(AssertionError, match="differs with autograd on"):
        conformance.check_grad_paths("broken.gradpath", broken_registry)


def test_first_stage_planes_off_the_range_ends_are_caught(broken_registry: Registry) -> None:
    with pytest.raises(AssertionError, match="near and far"):
        conformance.check_hypotheses("broken.centres", broken_registry)


def test_a_regularizer_that_reads_the_pixel_position_is_caught(broken_registry: Registry) -> None:
    conformance.check_contract("broken.ramp", broken_registry)
    with pytest.raises(AssertionError, match="does not shift the logits"):
        conformance.check_translation_equivariance("broken.ramp", broken_registry)


def test_a_check_refuses_a_kind_it_does_not_apply_to() -> None:
    with pytest.raises(conformance.NotApplicable, match="check_hypotheses"):
        conformance.check_hypotheses("mvskit.group_correlation")
    with pytest.raises(conformance.NotApplicable, match="check_gradients"):
        conformance.check_gradients("mvskit.inverse_depth")


def test_cases_hold_only_applicable_checks() -> None:
    cases = conformance.cases()
    kinds = {n: slot.kind for slot in SLOTS for n in conformance.component_names(slot.kind)}
    assert cases and all(conformance.applies(check, kinds[name]) for name, check in cases)
    samplers = {c.__name__ for n, c in cases if n == "mvskit.inverse_depth"}
    assert samplers == {"check_contract", "check_batch_independence", "check_hypotheses"}
    aggregators = {c.__name__ for n, c in cases if n == "mvskit.group_correlation"}
    assert {
        "check_source_permutation",
        "check_responds_to_sources",
        "check_grad_paths",
    } <= aggregators
    assert "check_hypotheses" not in aggregators and "check_features" not in aggregators
    regularizers = {c.__name__ for n, c in cases if n == "mvskit.reg2d"}
    assert "check_translation_equivariance" in regularizers
    assert "check_translation_equivariance" not in aggregators | samplers
