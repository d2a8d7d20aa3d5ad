"""GeoMVSNet parity: the converted official checkpoint reproduces the official outputs.

Runs on every fixture folder of the ``geomvsnet`` layout: ``checkpoint.pth``,
``inputs.pt``, ``outputs.pt`` (flat ``stage<s>.<name>`` keys), optional
``intermediates.pt`` and ``fixture_meta.json``. Sizes (B, V, H, W, D per stage) come from
the tensors, widths, groups and priors from the checkpoint, the refinement ratios from
``fixture_meta.json`` (constructor arguments). Comparisons follow the fixture README:

1. components, teacher-forced from ``intermediates.pt`` (when shipped): features, fusion
   inputs and output, cost volumes, the upsampled prior and the logits within
   ``rtol 1e-4, atol 1e-4 max|ref|``;
2. each stage alone on the official hypotheses and previous stage (needs only
   ``outputs.pt``): probabilities within 1e-4, depth at the official arg-max except at
   near-ties, filtered depth and inverse bounds where the depth agrees;
3. end to end per stage: at most 0.5 % of the pixels off by more than ``1e-4 |ref|`` for
   depth-like maps, at most 1 % whose probabilities are off by more than 1e-3, stage 1
   depth exact, and all probabilities within 1e-4 while no earlier depth differed.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import torch
from mvskit_baselines.geomvsnet.filter import frequency_filter
from torch import Tensor

import mvskit
from mvskit.geometry.hypotheses import inverse_bounds
from mvskit.geometry.warping import plane_sweep
from mvskit.kernel.records import StageOutput
from mvskit.network.checkpoint import convert_checkpoint
from tests.parity.conftest import fixture_dir
from tests.parity.official import batch_from_official, near_tie, parameter_count

FIXTURES = ["geomvsnet"]
DEPTH_LIKE = ("depth", "depth_hypo", "inverse_min_depth", "inverse_max_depth", "depth_filtered")
DEPTH_RTOL, DEPTH_FRACTION = 1e-4, 0.005
PROB_ATOL, PROB_FRACTION, PROB_CLEAN_ATOL = 1e-3, 0.01, 1e-4
TIE_MARGIN = 1e-5


def _load(path: Path) -> Any:
    return torch.load(path, map_location="cpu", weights_only=True)


class Fixture:
    def __init__(self, folder: Path, tmp: Path) -> None:
        self.folder = folder
        self.inputs = _load(folder / "inputs.pt")
        self.outputs = _load(folder / "outputs.pt")
        mid = folder / "intermediates.pt"
        self.intermediates = _load(mid) if mid.is_file() else None
        self.num_stages = len(self.inputs["proj_matrices"])
        S = self.num_stages
        meta_file = folder / "fixture_meta.json"
        meta = json.loads(meta_file.read_text()) if meta_file.is_file() else {}
        ctor = meta.get("constructor", {})
        self.ratios = [float(r) for r in ctor.get("depth_interal_ratio_stages", [0.5] * S)]
        D = [self.ref(s, "depth_hypo").shape[1] for s in range(S)]
        self.batch = batch_from_official(self.inputs)
        out, _ = convert_checkpoint(
            "geomvsnet-official",
            folder / "checkpoint.pth",
            tmp / "geomvsnet.ckpt",
            overrides=[
                f"model.sampler.num_hypotheses={D}",
                f"model.sampler.interval_ratio={[self.ratios[0], *self.ratios[:-1]]}",
            ],
        )
        self.network = mvskit.load_network(out)
        self.state = _load(folder / "checkpoint.pth")["model"]
        with torch.inference_mode():
            self.features = self.network.extract_features(self.batch.images)
            self.result = self.network(self.batch)

    def ref(self, s: int, name: str) -> Tensor:
        return self.outputs[f"stage{s + 1}.{name}"]

    def teacher(self, s: int) -> StageOutput | None:
        """The official stage ``s - 1`` as the previous stage of ``s``."""
        if s == 0:
            return None
        p = s - 1
        return StageOutput(
            depth=self.ref(p, "depth"),
            confidence=self.ref(p, "photometric_confidence"),
            prob=self.ref(p, "prob_volume"),
            hypotheses=self.ref(p, "depth_hypo"),
            extras={"depth_filtered": self.ref(p, "depth_filtered")},
        )


@pytest.fixture(scope="module", params=FIXTURES)
def fx(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Fixture:
    folder = fixture_dir(request.param)
    from mvskit.kernel.registry import Registry, use_registry

    with use_registry(Registry.from_entry_points(strict=True, disable="")):
        return Fixture(folder, tmp_path_factory.mktemp("geomvsnet"))


def _close(name: str, mine: Tensor, ref: Tensor) -> None:
    assert mine.shape == ref.shape, f"{name}: shape {tuple(mine.shape)} vs {tuple(ref.shape)}"
    scale = ref.abs().max().item()
    torch.testing.assert_close(mine, ref, rtol=1e-4, atol=1e-4 * scale + 1e-12, msg=name)


def _stage_maps(fx: Fixture, s: int, out: StageOutput) -> dict[str, Tensor]:
    assert "depth_filtered" in out.extras, (
        f"stage {s + 1} output has no extras['depth_filtered']: the network must merge "
        f"Component.stage_extras into each StageOutput"
    )
    inv_min, inv_max = inverse_bounds(out.depth, out.hypotheses, fx.ratios[s])
    return {
        "depth": out.depth,
        "depth_hypo": out.hypotheses,
        "inverse_min_depth": inv_min,
        "inverse_max_depth": inv_max,
        "depth_filtered": out.extras["depth_filtered"],
        "prob_volume": out.prob,
        "photometric_confidence": out.confidence,
    }


def test_end_to_end(fx: Fixture) -> None:
    report = []
    clean = True  # no depth pixel differed at an earlier stage
    for s, out in enumerate(fx.result.stages):
        mine = _stage_maps(fx, s, out)
        for name, value in mine.items():
            ref = fx.ref(s, name)
            assert value.shape == ref.shape, f"stage{s + 1}.{name}: shape {tuple(value.shape)}"
            diff = (value.double() - ref.double()).abs()
            if name in DEPTH_LIKE:
                frac = (diff > DEPTH_RTOL * ref.double().abs()).double().mean().item()
                if frac > DEPTH_FRACTION:
                    report.append(f"stage{s + 1}.{name}: {frac:.2%} of pixels off")
                continue
            per_pixel = diff.amax(1) if diff.dim() == 4 else diff
            frac = (per_pixel > PROB_ATOL).double().mean().item()
            if frac > PROB_FRACTION:
                report.append(f"stage{s + 1}.{name}: {frac:.2%} of pixels off by > {PROB_ATOL}")
            if clean and per_pixel.max().item() > PROB_CLEAN_ATOL:
                report.append(
                    f"stage{s + 1}.{name}: max error {per_pixel.max().item():.2e} although no "
                    f"earlier depth differed"
                )
        if s == 0 and not torch.equal(out.depth, fx.ref(0, "depth")):
            report.append("stage1.depth is not exactly the official depth")
        clean = clean and torch.equal(out.depth, fx.ref(s, "depth"))
    for name, value in (
        ("depth", fx.result.depth),
        ("photometric_confidence", fx.result.confidence),
    ):
        if name in fx.outputs:
            frac = (
                ((value - fx.outputs[name]).abs() > 1e-4 * fx.outputs[name].abs().clamp(min=1))
                .double()
                .mean()
                .item()
            )
            if frac > DEPTH_FRACTION:
                report.append(f"{name}: {frac:.2%} of pixels off")
    assert not report, "; ".join(report)


@pytest.mark.parametrize("stage", [0, 1, 2, 3])
def test_stage_with_official_hypotheses(fx: Fixture, stage: int) -> None:
    if stage >= fx.num_stages:
        pytest.skip(f"fixture has {fx.num_stages} stages")
    net = fx.network
    ctx = net.stage_context(stage, fx.batch, fx.teacher(stage))
    with torch.inference_mode():
        hypotheses = net.samplers[stage](ctx)
        out = net.forward_stage(
            stage, fx.features[stage], ctx, hypotheses=fx.ref(stage, "depth_hypo")
        )
    key = f"stage{stage + 1}"
    torch.testing.assert_close(hypotheses, fx.ref(stage, "depth_hypo"), rtol=1e-6, atol=0, msg=key)
    torch.testing.assert_close(out.prob, fx.ref(stage, "prob_volume"), rtol=0, atol=1e-4, msg=key)
    ties = near_tie(fx.ref(stage, "prob_volume"), TIE_MARGIN)
    wrong = (out.depth != fx.ref(stage, "depth")) & ~ties
    assert not wrong.any(), f"{key}.depth: {int(wrong.sum())} non-tie pixels differ"
    agree = out.depth == fx.ref(stage, "depth")
    mine = _stage_maps(fx, stage, out)
    for name in ("inverse_min_depth", "inverse_max_depth"):
        bad = ((mine[name] - fx.ref(stage, name)).abs() > 1e-5 * fx.ref(stage, name).abs()) & agree
        assert not bad.any(), f"{key}.{name}: {int(bad.sum())} pixels off"
    if bool(agree.all()):
        _close(f"{key}.depth_filtered", mine["depth_filtered"], fx.ref(stage, "depth_filtered"))


def test_frequency_filter_on_official_depth(fx: Fixture) -> None:
    """The filter applied to each official depth map gives the official filtered map."""
    rhos = fx.network.config.model.aggregator
    for s in range(fx.num_stages):
        rho = rhos.config(s).filter_rho
        mine = frequency_filter(fx.ref(s, "depth"), rho)
        _close(f"stage{s + 1}.depth_filtered", mine, fx.ref(s, "depth_filtered"))


def _components(fx: Fixture) -> dict[str, Tensor]:
    """Each component run on the official inputs of the fixture's intermediates."""
    net, mid, batch = fx.network, fx.intermediates, fx.batch
    assert mid is not None
    got: dict[str, Tensor] = {}
    for s, name in enumerate(
        ["CoarestFeatureNet.stage1"] + [f"FeatureNet.stage{k}" for k in range(2, 5)]
    ):
        got[name] = fx.features[s]
    for s in range(fx.num_stages):
        key = f"stage{s + 1}"
        ctx = net.stage_context(s, batch, fx.teacher(s))
        agg, reg = net.aggregators[s], net.regularizers[s]
        official_feats = mid.get(f"FeatureNet.{key}", mid.get(f"CoarestFeatureNet.{key}"))
        ref_feat = official_feats[:, 0]
        if agg.fuses:
            got[f"{key}.geofusion_in_ref_img"] = ctx.ref_image
            got[f"{key}.geofusion_out_ref_feat"] = agg.fuse(ref_feat, ctx)
            ref_feat = mid.get(f"{key}.geofusion_out_ref_feat", ref_feat)
        warped = plane_sweep(official_feats[:, 1:], ctx.proj_src_from_ref, fx.ref(s, "depth_hypo"))
        got[f"{key}.cost_volume"] = agg.correlate(ref_feat, warped)
        cost = mid.get(f"{key}.cost_volume", got[f"{key}.cost_volume"])
        if reg.uses_prior:
            got[f"{key}.prob_volume_last_up"] = reg.upsampled_prior(cost, ctx).squeeze(1)
        got[f"{key}.prob_logits"] = reg(cost, ctx)
    return got


def test_components(fx: Fixture) -> None:
    if fx.intermediates is None:
        pytest.skip("fixture ships no intermediates.pt")
    mid = fx.intermediates
    with torch.inference_mode():
        got = _components(fx)
        for s in range(1, fx.num_stages):
            key = f"stage{s + 1}"
            name = f"{key}.geofusion_in_depth_last_up"
            if name in mid:  # what the fusion sees of the official previous filtered depth
                ctx = fx.network.stage_context(s, fx.batch, fx.teacher(s))
                got[name] = fx.network.aggregators[s].previous_depth(ctx, mid[name].shape[-2:])
    compared = []
    for name, ref in mid.items():
        if name.endswith(".prob_logits_pre_relu"):
            # the regularizer's head ends in a ReLU
            _close(name, got[name.replace("_pre_relu", "")], ref.clamp(min=0))
            compared.append(name)
        elif name in got:
            _close(name, got[name], ref)
            compared.append(name)
    assert len(compared) == len(mid), f"not compared: {sorted(set(mid) - set(compared))}"


def test_unused_official_weights_change_nothing(fx: Fixture) -> None:
    """``FeatureNet.out1`` and the coarse pyramid's top-down layers are loaded but unused."""
    net = fx.network
    feature = net.feature
    unused = [feature.fine.out1] + [
        getattr(feature.coarse, n) for n in ("inner1", "inner2", "inner3", "out2", "out3", "out4")
    ]
    saved = [{k: v.clone() for k, v in m.state_dict().items()} for m in unused]
    try:
        with torch.no_grad():
            for m in unused:
                for p in m.parameters():
                    p.normal_()
            feats = net.extract_features(fx.batch.images)
    finally:
        for m, state in zip(unused, saved):
            m.load_state_dict(state)
    for s, (a, b) in enumerate(zip(feats, fx.features)):
        assert torch.equal(a, b), f"stage {s + 1} features depend on an unused layer"


def test_parameter_count(fx: Fixture) -> None:
    assert sum(p.numel() for p in fx.network.parameters()) == parameter_count(fx.state)


def test_key_map_covers_the_manifest(fx: Fixture) -> None:
    """Every official key maps to exactly one mvskit key of the same shape, and every
    mvskit key is covered."""
    from mvskit_baselines.geomvsnet.convert import KEY_MAP

    manifest = fx.folder / "state_dict_manifest.json"
    entries = (
        json.loads(manifest.read_text())["keys"]
        if manifest.is_file()
        else [{"key": k, "shape": list(v.shape)} for k, v in fx.state.items()]
    )
    ours = fx.network.state_dict()
    targets = []
    for entry in entries:
        new = KEY_MAP.map_key(entry["key"])
        assert new is not None and new in ours, f"{entry['key']} -> {new}: not an mvskit key"
        assert list(ours[new].shape) == entry["shape"], f"{entry['key']}: shape"
        targets.append(new)
    assert len(set(targets)) == len(targets) == len(ours)
