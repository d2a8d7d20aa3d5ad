"""Reduced-precision inference and the per-part profile of a forward."""

from __future__ import annotations

import pytest
import torch

import mvskit
from mvskit.network.cascade import PRECISIONS
from mvskit.profiling.breakdown import PARTS, format_breakdown, profile_forward
from mvskit.testing.conformance import tiny_batch
from tests.unit.helpers import small_icg

#: a narrow ICG network (D = 8, 8, 4, 4: CVA shares equal coarse and fine volumes)
SMALL = small_icg("[8,8,4,4]")


@pytest.fixture(scope="module")
def net() -> mvskit.CascadeMVSNet:
    torch.manual_seed(0)
    return mvskit.build_network("icg_mvsnet", SMALL).eval()


def _run(net: mvskit.CascadeMVSNet, precision: str) -> mvskit.MVSOutput:
    net.set_precision(precision)  # type: ignore[arg-type]
    try:
        with torch.no_grad():
            return net(tiny_batch())
    finally:
        net.set_precision("fp32")


def test_bf16_keeps_hypotheses_geometry_and_outputs_in_float32(net: mvskit.CascadeMVSNet) -> None:
    ref, low = _run(net, "fp32"), _run(net, "bf16")
    for b in low.stages:
        assert b.depth.dtype == b.prob.dtype == b.logits.dtype == torch.float32
        # softmax in float32: the probabilities sum to one at float32 precision
        torch.testing.assert_close(b.prob.sum(1), torch.ones_like(b.depth), atol=1e-5, rtol=0)
    # stage 1's hypotheses come from the depth range alone: bit-identical
    assert torch.equal(ref.stages[0].hypotheses, low.stages[0].hypotheses)
    # and the logits differ only by reduced-precision rounding, not by a broken path
    diffs = [(a.prob - b.prob).abs().max().item() for a, b in zip(ref.stages, low.stages)]
    assert 0 < max(diffs) < 0.05, diffs


def test_autocast_runs_the_convolutions_in_the_chosen_type(net: mvskit.CascadeMVSNet) -> None:
    seen: list[torch.dtype] = []
    hook = torch.nn.modules.module.register_module_forward_hook(
        lambda m, _i, out: (
            seen.append(out.dtype)
            if isinstance(m, torch.nn.Conv2d) and isinstance(out, torch.Tensor)
            else None
        )
    )
    try:
        _run(net, "bf16")
    finally:
        hook.remove()
    assert seen and set(seen) == {torch.bfloat16}


def test_unknown_precision_is_refused(net: mvskit.CascadeMVSNet) -> None:
    with pytest.raises(ValueError, match="precision must be one of fp32, bf16, fp16"):
        net.set_precision("int8")  # type: ignore[arg-type]
    assert set(PRECISIONS) == {"fp32", "bf16", "fp16"}


def test_cli_names_the_same_precisions() -> None:
    from mvskit.cli.common import PRECISIONS as CLI_PRECISIONS

    assert tuple(PRECISIONS) == CLI_PRECISIONS


def test_profile_covers_every_stage_and_part(net: mvskit.CascadeMVSNet) -> None:
    b = profile_forward(net, tiny_batch())
    expected = {"features"} | {f"stage{s}.{p}" for s in range(4) for p in PARTS}
    assert set(b.scopes) == expected
    assert all(v >= 0 for v in b.scopes.values())
    assert b.total_s == pytest.approx(sum(b.scopes.values()))
    names = [op for op, _, _ in b.ops]
    assert "aten::grid_sampler_2d" in names
    calls = dict((op, c) for op, _, c in b.ops)
    # inference warps each source when its (streaming) aggregator reaches it: one
    # grid_sample per source and stage, timed as the warp, not as the aggregation
    assert calls["aten::grid_sampler_2d"] == 4 * (tiny_batch().num_views - 1)
    assert all(b.scopes[f"stage{s}.warp"] > 0 for s in range(4))
    text = format_breakdown(b)
    assert "stage 4" in text and "regularize" in text and "aten::grid_sampler_2d" in text


def test_an_enclosing_autocast_leaves_geometry_and_head_in_float32(
    net: mvskit.CascadeMVSNet,
) -> None:
    """AMP training wraps the whole forward in autocast; the parts that must stay float32
    switch it off, so the warp of a float32 feature map is the float32 warp."""
    ref = _run(net, "fp32")
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        amp = net(tiny_batch())
    assert torch.equal(ref.stages[0].hypotheses, amp.stages[0].hypotheses)
    for stage in amp.stages:
        assert stage.prob.dtype == stage.depth.dtype == torch.float32


def test_plane_sweep_of_low_precision_features_samples_in_float32() -> None:
    from mvskit.geometry.warping import plane_sweep

    gen = torch.Generator().manual_seed(0)
    src = torch.rand(1, 2, 4, 16, 20, generator=gen)
    proj = torch.eye(4).expand(1, 2, 4, 4).clone()
    proj[:, :, 0, 3] = 37.0  # a horizontal shift of the source camera
    hyp = torch.linspace(400.0, 900.0, 3).view(1, 3, 1, 1).expand(1, 3, 16, 20).contiguous()
    full = plane_sweep(src.bfloat16().float(), proj, hyp)
    low = plane_sweep(src.bfloat16(), proj, hyp)
    assert low.dtype == torch.float32
    assert torch.equal(full, low)


def test_bench_measures_each_precision_and_prints_the_profile(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from mvskit.cli import main

    args = ["bench", "mvster", "--size", "32x64", "--views", "2", "--repeats", "1"]
    assert main([*args, "--precision", "fp32", "bf16", "--profile"]) == 0
    out = capsys.readouterr().out
    rows = [line.split() for line in out.splitlines() if line.startswith("mvster ")]
    assert [r[1] for r in rows] == ["fp32", "bf16"]
    assert out.count("time per forward by part") == 2 and "aten::grid_sampler_2d" in out


def test_benchmarks_name_the_cpu_its_kernel_instruction_set_and_huge_pages() -> None:
    from mvskit.profiling.forward import cpu_description
    from mvskit.utils import hugepages

    text = cpu_description()
    isa = torch.backends.cpu.get_cpu_capability()
    mode = hugepages.kernel_mode() or "unknown"
    assert text.endswith(f", torch CPU kernels {isa}, huge pages {mode}")
    assert not text.startswith(",")
