"""The core components keep their config and spec, build their networks from them, and
refuse bad settings with messages that name the values."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch

from mvskit.components import (
    FPN,
    GroupCorrelation,
    InverseDepthSampler,
    LinearDepthSampler,
    Reg2d,
)
from mvskit.kernel.records import AggregatorSpec, RegularizerSpec, StageSpec

F64 = torch.float64
FIRST = RegularizerSpec(
    index=0, num_stages=2, stride=2, feature_channels=32, num_hypotheses=2, cost_channels=8
)


def test_components_keep_their_config_and_spec() -> None:
    spec = StageSpec(index=0, num_stages=2, stride=2, feature_channels=32)
    agg_spec = AggregatorSpec(
        index=0, num_stages=2, stride=2, feature_channels=32, num_hypotheses=4
    )
    built = [
        (InverseDepthSampler, InverseDepthSampler.Config(num_hypotheses=4), spec),
        (LinearDepthSampler, LinearDepthSampler.Config(num_hypotheses=4), spec),
        (GroupCorrelation, GroupCorrelation.Config(groups=4), agg_spec),
        (Reg2d, Reg2d.Config(base_channels=4), FIRST),
    ]
    for cls, config, s in built:
        component = cls(config, s)
        assert component.config is config and component.spec is s, cls.__name__
    fpn = FPN(FPN.Config(base_channels=4), 4)
    assert isinstance(fpn.config, FPN.Config) and fpn.config.base_channels == 4
    assert [i.channels for i in fpn.feature_info] == [32, 16, 8, 4]


def test_reg2d_is_built_with_the_configured_width_on_the_declared_cost() -> None:
    reg = Reg2d(Reg2d.Config(base_channels=4), FIRST)
    assert tuple(reg.net.conv0.conv.weight.shape[:2]) == (4, 8)
    assert reg.size_multiple == 8


def test_groups_that_do_not_divide_the_features_are_refused_with_the_numbers() -> None:
    spec = AggregatorSpec(index=0, num_stages=1, stride=1, feature_channels=32, num_hypotheses=4)
    message = "groups=3 does not divide the 32 feature channels of this stage"
    with pytest.raises(ValueError, match="^" + re.escape(message) + "$"):
        GroupCorrelation(GroupCorrelation.Config(groups=3), spec)


def test_inverse_refinement_after_two_planes_is_refused_with_the_count() -> None:
    spec = StageSpec(index=1, num_stages=2, stride=1, feature_channels=8, previous=FIRST)
    message = (
        "refining in inverse depth reads planes 1 and 2 of the previous stage, which has "
        "2 hypotheses"
    )
    with pytest.raises(ValueError, match="^" + re.escape(message) + "$"):
        InverseDepthSampler(InverseDepthSampler.Config(num_hypotheses=4), spec)


def test_group_correlation_is_the_weighted_mean_with_weights_over_sqrt_channels() -> None:
    """Against numpy, to 1e-13: the 1/sqrt(C) of the weights (C the feature channels, not
    the groups or a spatial size) shows against the 1e-8 of the weight sum."""
    B, S, C, D, H, W, G, T = 2, 2, 16, 3, 4, 5, 4, 2.0
    spec = AggregatorSpec(index=0, num_stages=1, stride=1, feature_channels=C, num_hypotheses=D)
    agg = GroupCorrelation(GroupCorrelation.Config(groups=G, temperature=T), spec)
    gen = torch.Generator().manual_seed(0)
    ref = torch.randn(B, C, H, W, generator=gen, dtype=F64)
    warped = torch.randn(B, S, C, D, H, W, generator=gen, dtype=F64)
    got = agg.correlate(ref, warped).numpy()
    r, w = ref.numpy(), warped.numpy()
    cor = (w * r[:, None, :, None]).reshape(B, S, G, C // G, D, H, W).mean(3)
    logits = cor.sum(2) / T
    e = np.exp(logits - logits.max(2, keepdims=True))
    a = e / e.sum(2, keepdims=True) / np.sqrt(C)
    want = (a[:, :, None] * cor).sum(1) / (1e-8 + a.sum(1))[:, None]
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-16)
    assert agg.out_channels == G and agg.cost_spec.channels == G
    assert agg.cost_spec.num_hypotheses == D
