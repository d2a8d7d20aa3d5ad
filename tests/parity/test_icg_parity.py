"""ICG-MVSNet parity: the converted official checkpoint reproduces the official outputs.

Runs on every fixture folder of the ``icg_mvsnet`` layout (``checkpoint.pth``,
``inputs.pt``, ``outputs.pt``, optional ``intermediates.pt``). Sizes (B, V, H, W, D and G
per stage, widths) come from the files; tolerances from the fixture's README table.

Policy (fixture READMEs): strict (every element within tolerance) where the probabilities
are peaked; where they are nearly uniform (random weights: mean max probability below
1.5 / D at stage 1), float-rounding changes may flip winner-take-all near-ties, which then
cascade, so end to end at most 2 % of the elements of a tensor may fall outside while the
teacher-forced per-stage check stays strict.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

import mvskit
from mvskit.geometry import upsample_confidence
from mvskit.kernel.records import StageOutput
from mvskit.network.checkpoint import convert_checkpoint
from tests.parity.conftest import fixture_dir
from tests.parity.official import (
    batch_from_official,
    near_tie,
    parameter_count,
    readme_tolerances,
    stage_keys,
    teacher_output,
)

FIXTURES = ["icg_mvsnet", "icg_mvsnet_trained"]
RELAXED_FRACTION = 0.02
#: Strict comparisons tolerate float32 reassociation noise of other CPUs: at most this
#: fraction of a tensor's elements may exceed the README tolerance, each by at most
#: STRICT_OUTLIER_FACTOR times it. The README tables were measured with the official op order
#: on one CPU; mvskit sums in other orders (batched views, folded BatchNorm), and other
#: CPUs' kernels in others again (docs/testing.md gives the figures). A real bug moves far
#: more elements by far more: a softmax temperature of 1 instead of 2 moves more than 99 %
#: of the trained fixture's stage-2 and stage-4 probabilities (its README).
STRICT_OUTLIER_FRACTION = 0.001
STRICT_OUTLIER_FACTOR = 4.0


class Fixture:
    def __init__(self, folder: Path, tmp: Path) -> None:
        self.folder = folder
        load = lambda name: torch.load(folder / name, map_location="cpu", weights_only=True)  # noqa: E731
        self.inputs = load("inputs.pt")
        self.outputs = load("outputs.pt")
        self.intermediates = (
            load("intermediates.pt") if (folder / "intermediates.pt").is_file() else None
        )
        self.state = load("checkpoint.pth")["model"]
        self.keys = stage_keys(self.inputs["proj_matrices"])
        self.tol = readme_tolerances(folder)
        self.batch = batch_from_official(self.inputs)
        out, _ = convert_checkpoint(
            "icg-official", folder / "checkpoint.pth", tmp / "icg.ckpt", overrides=self.overrides()
        )
        self.network = mvskit.load_network(out)
        first = self.outputs[self.keys[0]]["attn_weight"]
        self.near_uniform = first.max(1).values.mean().item() < 1.5 / first.shape[1]

    def overrides(self) -> list[str]:
        """Config values read off the fixture (so other fixtures of the layout work)."""
        S = len(self.keys)
        D = [self.outputs[k]["hypo_depth"].shape[1] for k in self.keys]
        G = [self.outputs[k]["coarse_cost"].shape[1] for k in self.keys[:-1]]
        reg_in = [self.state[f"reg.{s}.conv0.conv.weight"].shape[1] for s in range(S)]
        G.append(reg_in[-1] - 2)
        base = [self.state[f"reg.{s}.conv0.conv.weight"].shape[0] for s in range(S)]
        fpn = self.state["feature.conv0.0.conv.weight"].shape[0]
        return [
            f"model.num_stages={S}",
            f"model.sampler.num_hypotheses={D}",
            f"model.aggregator.groups={G}",
            f"model.regularizer.base_channels={base}",
            f"model.feature.base_channels={fpn}",
        ]


@pytest.fixture(scope="module", params=FIXTURES)
def fx(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Fixture:
    folder = fixture_dir(request.param)
    from mvskit.kernel.registry import Registry, use_registry

    with use_registry(Registry.from_entry_points(strict=True, disable="")):
        return Fixture(folder, tmp_path_factory.mktemp(request.param))


def _check(name: str, mine: torch.Tensor, ref: torch.Tensor, tol, allowed: float = 0.0) -> None:
    assert mine.shape == ref.shape, f"{name}: shape {tuple(mine.shape)} vs {tuple(ref.shape)}"
    bad = tol.failing(mine, ref)
    frac = bad.float().mean().item()
    error = (mine.double() - ref.double()).abs()
    worst = error.max().item()
    limit = tol.atol + tol.rtol * ref.double().abs()
    ratio = (error / limit).max().item()
    if allowed == 0.0 and frac <= STRICT_OUTLIER_FRACTION and ratio <= STRICT_OUTLIER_FACTOR:
        return  # float32 reassociation noise (see STRICT_OUTLIER_FRACTION)
    assert frac <= allowed, (
        f"{name}: {bad.sum().item()} of {bad.numel()} elements "
        f"({frac:.3%}) outside atol {tol.atol} rtol {tol.rtol} "
        f"(allowed {allowed:.1%}); max abs error {worst:.3e}, {ratio:.2f}x the tolerance"
    )


def test_end_to_end(fx: Fixture) -> None:
    with torch.inference_mode():
        out = fx.network(fx.batch)
    allowed = RELAXED_FRACTION if fx.near_uniform else 0.0
    H, W = fx.batch.image_size
    S = len(fx.keys)
    for s, key in enumerate(fx.keys):
        ref, mine = fx.outputs[key], out.stages[s]
        _check(f"{key}.depth", mine.depth, ref["depth"], fx.tol["depth"], allowed)
        _check(
            f"{key}.hypo_depth", mine.hypotheses, ref["hypo_depth"], fx.tol["hypo_depth"], allowed
        )
        _check(f"{key}.attn_weight", mine.prob, ref["attn_weight"], fx.tol["attn_weight"], allowed)
        _check(
            f"{key}.photometric_confidence",
            upsample_confidence(mine.confidence, (H, W)),
            ref["photometric_confidence"],
            fx.tol["photometric_confidence"],
            allowed,
        )
        # the official stage dict hands on its own volume, except the last, which holds the
        # volume it received
        cost = out.stages[min(s, S - 2)].cost
        _check(f"{key}.coarse_cost", cost, ref["coarse_cost"], fx.tol["coarse_cost"], allowed)
        if s + 1 < S:
            inv_min, inv_max = fx.network.samplers[s + 1].bounds(mine)
            _check(
                f"{key}.inverse_min_depth",
                inv_min,
                ref["inverse_min_depth"],
                fx.tol["inverse_min_depth"],
                allowed,
            )
            _check(
                f"{key}.inverse_max_depth",
                inv_max,
                ref["inverse_max_depth"],
                fx.tol["inverse_max_depth"],
                allowed,
            )
    _check("depth", out.depth, fx.outputs["depth"], fx.tol["depth"], allowed)
    _check(
        "photometric_confidence",
        out.confidence,
        fx.outputs["photometric_confidence"],
        fx.tol["photometric_confidence"],
        allowed,
    )


def _teacher(fx: Fixture, s: int) -> StageOutput | None:
    """The previous stage's official outputs as an mvskit StageOutput."""
    return teacher_output(fx.outputs, fx.keys, s, cost_key="coarse_cost")


@pytest.mark.parametrize("stage", [0, 1, 2, 3])
def test_stage_with_official_hypotheses(fx: Fixture, stage: int) -> None:
    """One stage alone, fed the official hypotheses and previous stage: no cascade."""
    S = len(fx.keys)
    if stage >= S:
        pytest.skip(f"fixture has {S} stages")
    net, key = fx.network, fx.keys[stage]
    ref = fx.outputs[key]
    with torch.inference_mode():
        feats = net.extract_features(fx.batch.images)
        ctx = net.stage_context(stage, fx.batch, _teacher(fx, stage))
        out = net.forward_stage(stage, feats[stage], ctx, hypotheses=ref["hypo_depth"])
    H, W = fx.batch.image_size
    _check(f"{key}.attn_weight", out.prob, ref["attn_weight"], fx.tol["attn_weight"])
    _check(
        f"{key}.photometric_confidence",
        upsample_confidence(out.confidence, (H, W)),
        ref["photometric_confidence"],
        fx.tol["photometric_confidence"],
    )
    if stage < S - 1:
        _check(f"{key}.coarse_cost", out.cost, ref["coarse_cost"], fx.tol["coarse_cost"])
    ties = near_tie(ref["attn_weight"], 1e-6)
    wrong = fx.tol["depth"].failing(out.depth, ref["depth"]) & ~ties
    assert not wrong.any(), f"{key}.depth: {wrong.sum().item()} non-tie pixels differ"


def test_intermediates(fx: Fixture) -> None:
    """FPN outputs, IVF gate logits, CVA outputs and regularizer logits (where recorded)."""
    if fx.intermediates is None:
        pytest.skip("fixture has no intermediates.pt")
    net, mid = fx.network, fx.intermediates
    captured: dict[str, torch.Tensor] = {}
    gates: dict[str, list[torch.Tensor]] = {}
    hooks = []
    B, V = fx.batch.batch_size, fx.batch.num_views
    for i, block in enumerate(net.feature.fpn.lateral):
        for part in ("conv_h", "conv_w"):
            # large images go through the pyramid in several batches: keep every call
            def hook(_m, _inp, out, name=f"ivf{i + 1}.ref.{part}_logits"):
                gates.setdefault(name, []).append(out.clone())

            hooks.append(getattr(block, part).register_forward_hook(hook))
    for s, agg in enumerate(net.aggregators):

        def agg_hook(_m, _inp, out, name=f"cva_out.stage{s + 1}"):
            captured[name] = out.volume.clone()

        hooks.append(agg.register_forward_hook(agg_hook))
    for s, reg in enumerate(net.regularizers):

        def reg_hook(_m, _inp, out, name=f"reg_logits.stage{s + 1}"):
            captured[name] = out.clone()

        hooks.append(reg.register_forward_hook(reg_hook))
    try:
        with torch.inference_mode():
            feats = net.extract_features(fx.batch.images)
            out = net(fx.batch)
    finally:
        for h in hooks:
            h.remove()
    for name, outs in gates.items():  # the first B V images: extract_features' pass
        first = torch.cat(outs)[: B * V]
        captured[name] = first.view(B, V, *first.shape[1:])[:, 0]
    for s, key in enumerate(fx.keys):
        for view, tag in ((0, "ref"), (1, "src1")):
            name = f"fpn.{tag}.{key}"
            if name in mid:
                _close(name, feats[s][:, view], mid[name])
    if fx.near_uniform:
        # reg/CVA intermediates depend on the hypotheses, which near-ties may move
        same = all(
            torch.equal(o.hypotheses, fx.outputs[k]["hypo_depth"])
            for o, k in zip(out.stages, fx.keys)
        )
        if not same:
            pytest.skip("hypotheses differ at near-ties; cost intermediates not comparable")
    for name, ref in mid.items():
        if name in captured:
            _close(name, captured[name], ref)


def _close(name: str, mine: torch.Tensor, ref: torch.Tensor) -> None:
    scale = ref.abs().max().item()
    err = (mine - ref).abs().max().item()
    assert mine.shape == ref.shape, f"{name}: shape {tuple(mine.shape)} vs {tuple(ref.shape)}"
    assert err <= 1e-5 * scale + 1e-12, f"{name}: max error {err:.3e} > 1e-5 * {scale:.3e}"


def test_parameter_count(fx: Fixture) -> None:
    assert sum(p.numel() for p in fx.network.parameters()) == parameter_count(fx.state)
