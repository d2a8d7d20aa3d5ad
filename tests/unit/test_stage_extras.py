"""Components' declared extras reach the stage output and the next stage's context."""

from __future__ import annotations

from typing import Literal

import pytest
import torch

import mvskit
from mvskit.components import CorrelationSettings, GroupCorrelation, InverseDepthSampler
from mvskit.kernel.config import ComponentConfig
from mvskit.kernel.interfaces import ALWAYS_PROVIDED, PREVIOUS_COST, ContextKey
from mvskit.kernel.records import AggregatorSpec, RegularizerSpec, StageSpec
from mvskit.kernel.registry import Registry, hookimpl
from mvskit.kernel.slots import slot
from mvskit.network import AssemblyError
from mvskit.testing.conformance import tiny_batch
from tests.unit.helpers import registry_with


class HalfDepth(InverseDepthSampler):
    """Adds half the chosen depth as an extra."""

    provides = frozenset({"half_depth"})

    class Config(ComponentConfig):
        type: Literal["test.half_depth"] = "test.half_depth"
        num_hypotheses: int = 4
        interval_ratio: float = 0.5

    def stage_extras(self, output, ctx):
        return {"half_depth": output.depth / 2}


class NeedsHalf(GroupCorrelation):
    """Reads the previous stage's half depth (when there is a previous stage)."""

    class Config(CorrelationSettings):
        type: Literal["test.needs_half"] = "test.needs_half"
        groups: int = 4

    def __init__(self, config, spec):
        super().__init__(config, spec)
        self.seen: list[torch.Tensor] = []

    @property
    def requires(self):
        return frozenset() if self.spec.is_first else frozenset({"previous.extras.half_depth"})

    def forward(self, ref, warped, ctx):
        if ctx.previous is not None:
            self.seen.append(ctx.previous.extras["half_depth"])
        return super().forward(ref, warped, ctx)


@pytest.fixture
def reg() -> Registry:
    return registry_with("test", HalfDepth, NeedsHalf)


def _model(sampler: str) -> dict:
    return {
        "model": {
            "num_stages": 4,
            "feature": {"type": "mvskit.fpn"},
            "sampler": {"type": sampler, "num_hypotheses": 4},
            "aggregator": {"type": "test.needs_half", "groups": 4},
            "regularizer": {"type": "mvskit.reg2d"},
        }
    }


def test_extras_flow_to_the_next_stage(reg: Registry) -> None:
    net = mvskit.build_network(_model("test.half_depth"), registry=reg).eval()
    with torch.inference_mode():
        out = net(tiny_batch(batch_size=1))
    for stage in out.stages:
        torch.testing.assert_close(stage.extras["half_depth"], stage.depth / 2)
    assert len(net.aggregators[1].seen) == 1
    torch.testing.assert_close(net.aggregators[1].seen[0], out.stages[0].depth / 2)


def test_missing_provider_fails_at_assembly(reg: Registry) -> None:
    with pytest.raises(
        AssemblyError,
        match=r"test.needs_half, stage 2\) needs "
        r"previous.extras.half_depth",
    ):
        mvskit.build_network(_model("mvskit.inverse_depth"), registry=reg)


class MisspeltNeeds(GroupCorrelation):
    """Declares a context item that does not exist (``previous.costs``)."""

    class Config(CorrelationSettings):
        type: Literal["test.misspelt"] = "test.misspelt"

    @property
    def requires(self):
        return frozenset({"previous.costs"})


def test_an_unknown_context_item_is_refused_at_assembly(reg: Registry) -> None:
    class Plugin:
        @hookimpl
        def mvskit_register(self, register):
            register.component(MisspeltNeeds)

    reg.add_plugin(Plugin(), "misspelt")
    model = _model("mvskit.inverse_depth")
    model["model"]["aggregator"] = {"type": "test.misspelt", "groups": 4}
    with pytest.raises(AssemblyError, match=r"unknown context item 'previous.costs'"):
        mvskit.build_network(model, registry=reg)


def test_context_keys_name_the_vocabulary() -> None:
    assert ContextKey.extra("half_depth") == "previous.extras.half_depth"
    assert PREVIOUS_COST == "previous.cost" and PREVIOUS_COST not in ALWAYS_PROVIDED
    with pytest.raises(ValueError, match="previous.<field>"):
        ContextKey("next.depth")


def test_each_slot_gets_its_own_complete_spec(reg: Registry) -> None:
    net = mvskit.build_network(_model("test.half_depth"), registry=reg)
    for s in range(4):
        sampler, agg, regu = net.samplers[s], net.aggregators[s], net.regularizers[s]
        assert type(sampler.spec) is StageSpec is slot("sampler").spec
        assert type(agg.spec) is AggregatorSpec is slot("aggregator").spec
        assert type(regu.spec) is RegularizerSpec is slot("regularizer").spec
        assert sampler.spec.index == s and agg.spec.num_hypotheses == 4
        assert regu.spec.cost_channels == agg.out_channels
        assert (agg.spec.previous_cost is None) == (s == 0)
        assert regu.spec.previous == (net.regularizers[s - 1].spec if s else None)
