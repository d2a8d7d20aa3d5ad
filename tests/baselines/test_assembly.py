"""Swapping baseline components into presets, and assembly-time compatibility errors."""

from __future__ import annotations

import itertools

import pytest
import torch

import mvskit
from mvskit.network import AssemblyError
from tests.baselines.synthetic import plane_batch

FEATURES = ["icg.ivf_fpn", "mvskit.fpn", "baselines.geo_dual_fpn"]
AGGREGATORS = [
    "icg.cva",
    "mvskit.group_correlation",
    "baselines.geo_aggregator",
    "baselines.variance",
]
REGULARIZERS = ["mvskit.reg2d", "baselines.geo_reg2d", "baselines.unet3d"]
PRESETS = ["icg_mvsnet", "mvster", "geomvsnet", "casmvsnet_variance"]
SLOTS = {"feature": FEATURES, "aggregator": AGGREGATORS, "regularizer": REGULARIZERS}


def _one_line_swaps() -> list[tuple[str, str]]:
    swaps = []
    for preset in PRESETS:
        config = mvskit.load_config(preset)
        for slot, names in SLOTS.items():
            current = getattr(config.model, slot).name
            swaps += [(preset, f"model.{slot}.type={n}") for n in names if n != current]
    return swaps


def _run(net: mvskit.CascadeMVSNet, batch) -> None:
    H, W = batch.image_size
    for train in (True, False):
        net.train(train)
        with torch.set_grad_enabled(train):
            out = net(batch)
        assert out.depth.shape == (batch.batch_size, H, W)
        assert all(torch.isfinite(s.prob).all() for s in out.stages)


@pytest.mark.parametrize("preset, override", _one_line_swaps())
def test_one_line_swap_from_a_preset_runs(preset: str, override: str) -> None:
    """Each component of the four presets' slots can replace the preset's own with one
    override line, and the network runs in train and eval mode at 64x64, B = 2, V = 3."""
    torch.manual_seed(0)
    net = mvskit.build_network(preset, [override])
    assert getattr(net.config.model, override.split(".")[1]).name == override.split("=")[1]
    _run(net, plane_batch(batch_size=2, num_views=3))


@pytest.mark.parametrize(
    "feature, aggregator, regularizer", list(itertools.product(FEATURES, AGGREGATORS, REGULARIZERS))
)
def test_every_combination_assembles_and_runs(
    feature: str, aggregator: str, regularizer: str
) -> None:
    """Any feature extractor with any aggregator and any regularizer, on the icg_mvsnet
    preset (eval, B = 1, V = 2)."""
    torch.manual_seed(0)
    net = mvskit.build_network(
        "icg_mvsnet",
        [
            f"model.feature.type={feature}",
            f"model.aggregator.type={aggregator}",
            f"model.regularizer.type={regularizer}",
        ],
    ).eval()
    batch = plane_batch(batch_size=1, num_views=2)
    with torch.no_grad():
        out = net(batch)
    assert out.depth.shape == (1, 64, 64) and torch.isfinite(out.depth).all()


@pytest.mark.parametrize("preset", ["mvster", "geomvsnet", "casmvsnet_variance"])
def test_presets_run_in_float64(preset: str) -> None:
    net = mvskit.build_network(preset).double().eval()
    batch = plane_batch(batch_size=1, num_views=3, dtype=torch.float64)
    with torch.no_grad():
        out = net(batch)
    assert out.depth.dtype == torch.float64 and torch.isfinite(out.depth).all()


def test_fusion_widths_must_match_the_feature_extractor() -> None:
    with pytest.raises(AssemblyError) as err:
        mvskit.build_network("geomvsnet", ["model.feature.base_channels=16"])
    msg = str(err.value)
    assert "model.aggregator (baselines.geo_aggregator, stage 2)" in msg
    assert "model.feature gives 64 channels" in msg and "(32, 16, 8)" in msg


@pytest.mark.parametrize(
    ("override", "match"),
    [
        pytest.param(
            "model.aggregator.fusion=true",
            r"baselines\.geo_aggregator, stage 1\) needs previous\.extras\.depth_filtered",
            id="fusion-at-the-first-stage",
        ),
        pytest.param(
            "model.aggregator.filter_rho=[9.0, null, 2.0, 1.0]",
            r"stage 3\) needs previous\.extras\.depth_filtered",
            id="fusion-without-the-previous-filtered-depth",
        ),
        pytest.param(
            "model.regularizer.prior=true",
            r"baselines\.geo_reg2d, stage 1\) needs previous\.prob",
            id="probability-prior-at-the-first-stage",
        ),
    ],
)
def test_a_stage_without_what_it_needs_is_refused(override: str, match: str) -> None:
    with pytest.raises(AssemblyError, match=match):
        mvskit.build_network("geomvsnet", [override])


def test_auto_fusion_and_prior_follow_the_previous_stage() -> None:
    net = mvskit.build_network(
        "mvster",
        [
            "model.aggregator.type=baselines.geo_aggregator",
            "model.regularizer.type=baselines.geo_reg2d",
        ],
    )
    assert [a.fuses for a in net.aggregators] == [False, True, True, True]
    assert [r.uses_prior for r in net.regularizers] == [False, True, True, True]


def test_groups_must_divide_the_feature_channels() -> None:
    with pytest.raises(AssemblyError, match=r"baselines\.geo_aggregator, stage 4\).*groups=3"):
        mvskit.build_network("geomvsnet", ["model.aggregator.groups=[8, 8, 4, 3]"])


@pytest.mark.parametrize("preset", ["mvster", "geomvsnet", "casmvsnet_variance"])
def test_preset_round_trips_through_its_dump(preset: str) -> None:
    from mvskit.kernel.config import dump_config, load_config

    config = load_config(preset)
    assert load_config(dump_config(config)) == config
    assert config.loss is not None and config.loss.name.startswith("baselines.")
