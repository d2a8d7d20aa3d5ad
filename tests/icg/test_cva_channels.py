"""``icg.cva``'s cross-view channel counts: N_c from the previous stage, N_f from this one."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch
from mvskit_icg.cva import CrossViewAggregation

import mvskit
from mvskit.kernel.config import ConfigError
from mvskit.kernel.records import AggregatorSpec, CostSpec, RegularizerSpec
from mvskit.network import AssemblyError
from mvskit.testing.conformance import capture, tiny_batch
from tests.icg.helpers import tiny_cva

# the rows of the paper's Table 3, and a few unequal ones
COUNTS = [(0, 0), (0, 1), (1, 0), (1, 1), (2, 2), (3, 3), (4, 4), (2, 0), (0, 3), (3, 1)]


@pytest.mark.parametrize("n_c, n_f", COUNTS)
def test_declared_channels_are_produced_and_size_the_regularizer(n_c: int, n_f: int) -> None:
    net = tiny_cva(n_c, n_f)
    groups = [8, 8, 4, 4]
    expected = [groups[0]] + [g + n_c + n_f for g in groups[1:]]
    assert [a.out_channels for a in net.aggregators] == expected
    assert [r.net.conv0.conv.weight.shape[1] for r in net.regularizers] == expected
    batch = tiny_batch(batch_size=1, num_views=3, dtype=torch.float64)
    seen = capture(net, "regularizer", batch)
    D = [4, 4, 3, 3]
    assert [tuple(vol.shape[1:3]) for (vol,), _ in seen] == list(zip(expected, D))


@pytest.mark.parametrize("n_c, n_f", COUNTS)
def test_source_order_invariance(n_c: int, n_f: int) -> None:
    net = tiny_cva(n_c, n_f, share=n_c == n_f >= 1)
    batch = tiny_batch(batch_size=1, num_views=4, dtype=torch.float64)
    for s, ((ref, warped), ctx) in enumerate(capture(net, "aggregator", batch)):
        agg = net.aggregators[s]
        order = [2, 0, 1]
        views = torch.tensor([0, *[i + 1 for i in order]])
        permuted = replace(
            ctx,
            images=ctx.images[:, views],
            intrinsics=ctx.intrinsics[:, views],
            cam_from_world=ctx.cam_from_world[:, views],
        )
        with torch.no_grad():
            base = agg(ref, warped, ctx)
            perm = agg(ref, warped[:, order], permuted)
        assert base.volume.shape[1] == agg.out_channels
        torch.testing.assert_close(perm.volume, base.volume, rtol=1e-9, atol=1e-12)
        torch.testing.assert_close(perm.shared, base.shared, rtol=1e-9, atol=1e-12)


def test_stacking_order_is_coarse_then_fine_then_groups() -> None:
    """With the 1x1 output conv set to the identity, the volume is the stack itself:
    N_c coarse channels (branch output channel n D_f + d), N_f fine ones, the G groups."""
    n_c, n_f = 2, 3
    net = tiny_cva(n_c, n_f)
    batch = tiny_batch(batch_size=1, num_views=3, dtype=torch.float64)
    for s, ((ref, warped), ctx) in enumerate(capture(net, "aggregator", batch)):
        if s == 0:
            continue
        agg = net.aggregators[s]
        with torch.no_grad():
            ch = agg.output.weight.shape[0]
            agg.output.weight.copy_(torch.eye(ch, dtype=torch.float64)[..., None, None])
            agg.output.bias.zero_()
            out = agg(ref, warped, ctx)
            fused = agg.correlate(ref, warped)
            B, G, D, h, w = fused.shape
            prev = ctx.previous.cost
            coarse = agg.coarse(agg.upsample(prev.reshape(B, -1, *prev.shape[-2:])))
            fine = agg.fine(fused.reshape(B, G * D, h, w))
        vol = out.volume
        assert vol.shape == (B, G + n_c + n_f, D, h, w)
        torch.testing.assert_close(vol[:, :n_c], coarse.view(B, n_c, D, h, w))
        torch.testing.assert_close(vol[:, n_c : n_c + n_f], fine.view(B, n_f, D, h, w))
        torch.testing.assert_close(vol[:, n_c + n_f :], fused)
        torch.testing.assert_close(out.shared, fused)


def test_branch_widths_scale_with_the_counts_as_in_the_official_ablation() -> None:
    """Both layers of a branch are N times as wide as in the official (1, 1) model."""
    net = mvskit.build_network(
        "icg_mvsnet",
        [
            "model.aggregator.coarse_channels=2",
            "model.aggregator.fine_channels=3",
            "model.aggregator.share_branches=false",
        ],
    )
    stage3 = net.aggregators[2]  # previous volume 8 x 8, this one 4 x 4
    assert tuple(stage3.upsample.conv.weight.shape) == (64, 64, 4, 4)
    assert tuple(stage3.coarse[0].conv.weight.shape) == (2 * 8, 64, 3, 3)
    assert tuple(stage3.coarse[1].conv.weight.shape) == (2 * 4, 2 * 8, 1, 1)
    assert tuple(stage3.fine[0].conv.weight.shape) == (3 * 4, 16, 3, 3)
    assert tuple(stage3.fine[1].conv.weight.shape) == (3 * 4, 3 * 4, 1, 1)
    assert tuple(stage3.output.weight.shape) == ((4 + 5) * 4, (4 + 5) * 4, 1, 1)
    # (2, 2) with the official stage-2 sharing: one branch, used for both volumes
    shared = mvskit.build_network(
        "icg_mvsnet", ["model.aggregator.coarse_channels=2", "model.aggregator.fine_channels=2"]
    ).aggregators[1]
    assert not hasattr(shared, "fine") and shared.out_channels == 8 + 4
    assert tuple(shared.coarse[0].conv.weight.shape) == (2 * 8, 64, 3, 3)
    assert tuple(shared.coarse[1].conv.weight.shape) == (2 * 8, 2 * 8, 1, 1)


def test_default_is_the_official_one_plus_one() -> None:
    config = CrossViewAggregation.Config()
    assert (config.coarse_channels, config.fine_channels) == (1, 1)
    net = mvskit.build_network("icg_mvsnet")
    assert sum(p.numel() for p in net.parameters()) == 1471054
    assert [a.out_channels for a in net.aggregators] == [8, 10, 6, 6]


def test_zero_counts_are_plain_group_correlation() -> None:
    """(0, 0) takes nothing from either volume: no layers, the same network and outputs as
    the plain group correlation (the network without Cross-View Aggregation)."""
    zero = mvskit.build_network(
        "icg_mvsnet",
        [
            "model.aggregator.coarse_channels=0",
            "model.aggregator.fine_channels=0",
            "model.aggregator.share_branches=false",
        ],
    ).eval()
    plain = mvskit.build_network(
        "icg_mvsnet",
        ["model.aggregator.type=mvskit.group_correlation", "model.aggregator.groups=[8,8,4,4]"],
    ).eval()
    assert all(not a.requires for a in zero.aggregators)
    assert zero.state_dict().keys() == plain.state_dict().keys()
    zero.load_state_dict(plain.state_dict())
    batch = tiny_batch(batch_size=1, num_views=3)
    with torch.inference_mode():
        a, b = zero(batch), plain(batch)
    for x, y in zip(a.stages, b.stages):
        assert torch.equal(x.prob, y.prob) and torch.equal(x.depth, y.depth)


def test_only_the_fine_branch_needs_no_previous_cost() -> None:
    net = tiny_cva(0, 2)
    assert [bool(a.requires) for a in net.aggregators] == [False, False, False, False]
    assert not hasattr(net.aggregators[1], "upsample")
    net = tiny_cva(2, 0)
    assert [bool(a.requires) for a in net.aggregators] == [False, True, True, True]
    assert not hasattr(net.aggregators[1], "fine")


def test_negative_counts_are_refused() -> None:
    with pytest.raises(ConfigError, match=r"coarse_channels: Input should be greater than"):
        mvskit.build_network("icg_mvsnet", ["model.aggregator.coarse_channels=-1"])
    with pytest.raises(ConfigError, match=r"fine_channels: Input should be greater than"):
        mvskit.build_network("icg_mvsnet", ["model.aggregator.fine_channels=[1,1,-2,1]"])


@pytest.mark.parametrize("n_c, n_f", [(0, 1), (1, 0), (0, 0), (2, 1)])
def test_sharing_branches_needs_two_branches_of_one_width(n_c: int, n_f: int) -> None:
    with pytest.raises(
        AssemblyError,
        match=rf"\(icg.cva, stage 2\): share_branches needs a coarse and a fine branch of "
        rf"the same width .*coarse_channels={n_c} and fine_channels={n_f}",
    ):
        mvskit.build_network(
            "icg_mvsnet",
            [f"model.aggregator.coarse_channels={n_c}", f"model.aggregator.fine_channels={n_f}"],
        )


def test_coarse_channels_need_a_shared_previous_volume() -> None:
    first = RegularizerSpec(
        index=0, num_stages=2, stride=8, feature_channels=32, num_hypotheses=8, cost_channels=8
    )
    spec = AggregatorSpec(
        index=1, num_stages=2, stride=4, feature_channels=32, num_hypotheses=8, previous=first
    )
    config = CrossViewAggregation.Config(coarse_channels=1, fine_channels=1)
    with pytest.raises(ValueError, match=r"coarse_channels=1 needs the previous stage's cost"):
        CrossViewAggregation(config, spec)
    fine_only = CrossViewAggregation(config.model_copy(update={"coarse_channels": 0}), spec)
    assert fine_only.out_channels == 8 + 1
    shared = replace(spec, previous_cost=CostSpec(8, 8))
    assert CrossViewAggregation(config, shared).out_channels == 8 + 2
