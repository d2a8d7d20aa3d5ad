"""One-line config changes swap ICG's modules for plain ones; assembly resizes the rest."""

from __future__ import annotations

import pytest
import torch

import mvskit
from mvskit.network import AssemblyError
from mvskit.testing.conformance import tiny_batch


@pytest.mark.parametrize(
    "override, feature, aggregator",
    [
        ([], "icg.ivf_fpn", "icg.cva"),
        (["model.feature.type=mvskit.fpn"], "mvskit.fpn", "icg.cva"),
        (
            ["model.aggregator.type=mvskit.group_correlation"],
            "icg.ivf_fpn",
            "mvskit.group_correlation",
        ),
    ],
)
def test_one_line_swap_assembles_and_runs(override, feature, aggregator) -> None:
    # groups fixed to 8 so that the (defaulted) plain aggregator and CVA compare directly
    net = mvskit.build_network("icg_mvsnet", [*override, "model.aggregator.groups=8"]).eval()
    assert net.config.model.feature.name == feature
    assert net.config.model.aggregator.name == aggregator
    got = [reg.net.conv0.conv.weight.shape[1] for reg in net.regularizers]
    expected = [8, 10, 10, 10] if aggregator == "icg.cva" else [8, 8, 8, 8]
    assert got == expected  # sized from each aggregator's declared output channels
    batch = tiny_batch(batch_size=1, num_views=3)
    with torch.inference_mode():
        out = net(batch)
    assert out.depth.shape == (1, 64, 64) and torch.isfinite(out.depth).all()


def test_swapping_the_feature_extractor_keeps_parameter_layout_elsewhere() -> None:
    icg = mvskit.build_network("icg_mvsnet")
    plain = mvskit.build_network("icg_mvsnet", ["model.feature.type=mvskit.fpn"])
    only_icg = set(icg.state_dict()) - set(plain.state_dict())
    assert only_icg and all(k.startswith("feature.fpn.lateral.") for k in only_icg)


def test_incompatible_groups_fail_at_assembly_naming_the_component() -> None:
    with pytest.raises(AssemblyError, match=r"model.aggregator \(icg.cva, stage 4\).*groups=3"):
        mvskit.build_network("icg_mvsnet", ["model.aggregator.groups=[8,8,4,3]"])
