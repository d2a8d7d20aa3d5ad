"""MVSTER parity: the converted official checkpoint reproduces the official outputs.

Runs on every fixture folder of the ``mvster`` layout: ``checkpoint.pth`` and
``outputs.pt`` in the folder; ``inputs.pt``, ``tolerances.json`` and
``state_dict_manifest.json`` in the folder or its parent (the ``stress/`` variant shares
its parent's inputs). Sizes (B, V, H, W, D per stage) come from the tensors, widths and
groups from the checkpoint, ratios and the view-weight temperature from the manifest's
``model_config``, tolerances from ``tolerances.json`` (``stress`` for a folder of that
name, ``main`` otherwise), following the fixture README's comparison protocol:

1. teacher-forced per stage (official hypotheses in, so nothing cascades): probabilities
   within ``prob_atol``, depth bitwise equal except at official near-ties, inverse bounds
   within ``inverse_depth_rtol`` where the depth agrees;
2. end to end: per tensor at most ``max_violation_fraction`` of the elements outside
   tolerance;
3. intermediates (only when a fixture ships ``intermediates.pt``), teacher-forced.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest
import torch
from torch import Tensor

import mvskit
from mvskit.geometry import upsample_confidence
from mvskit.geometry.hypotheses import inverse_bounds
from mvskit.kernel.records import StageOutput
from mvskit.network.checkpoint import convert_checkpoint
from tests.parity.conftest import fixture_dir
from tests.parity.official import (
    batch_from_official,
    near_tie,
    parameter_count,
    stage_keys,
    teacher_output,
)

FIXTURES = ["mvster", "mvster/stress"]
PROB_KEYS = ("attn_weight", "photometric_confidence")


def _find(folder: Path, name: str) -> Path | None:
    for candidate in (folder / name, folder.parent / name):
        if candidate.is_file():
            return candidate
    return None


def _load(path: Path) -> Any:
    return torch.load(path, map_location="cpu", weights_only=True)


class Fixture:
    def __init__(self, folder: Path, tmp: Path) -> None:
        self.folder = folder
        inputs = _find(folder, "inputs.pt")
        tolerances = _find(folder, "tolerances.json")
        if inputs is None or tolerances is None:
            pytest.skip(f"{folder}: no inputs.pt / tolerances.json in it or its parent")
        self.inputs = _load(inputs)
        self.outputs = _load(folder / "outputs.pt")
        mid = _find(folder, "intermediates.pt")
        self.intermediates = _load(mid) if mid is not None and mid.parent == folder else None
        variant = "stress" if folder.name == "stress" else "main"
        tol = json.loads(tolerances.read_text())
        self.tf = tol["teacher_forced"][variant]
        self.e2e = tol["end_to_end"][variant]
        self.mid_factor = tol["intermediates"][variant]["atol_factor"]
        manifest = _find(folder, "state_dict_manifest.json")
        model_cfg = json.loads(manifest.read_text()).get("model_config", {}) if manifest else {}
        self.keys = stage_keys(self.inputs["proj_matrices"])
        S = len(self.keys)
        self.ratios = [float(r) for r in model_cfg.get("depth_interals_ratio", [0.5] * S)]
        self.temperature = float(model_cfg.get("attn_temp", 2.0))
        self.batch = batch_from_official(self.inputs)
        D = [self.outputs[k]["hypo_depth"].shape[1] for k in self.keys]
        overrides = [
            f"model.sampler.num_hypotheses={D}",
            # mvskit attaches a refinement ratio to the stage it refines
            f"model.sampler.interval_ratio={[self.ratios[0], *self.ratios[:-1]]}",
            f"model.aggregator.temperature={self.temperature}",
        ]
        out, self.notices = convert_checkpoint(
            "mvster-official", folder / "checkpoint.pth", tmp / "mvster.ckpt", overrides=overrides
        )
        self.network = mvskit.load_network(out)
        self.state = _load(folder / "checkpoint.pth")["model"]

    def bounds(self, s: int, out: StageOutput) -> tuple[Tensor, Tensor]:
        """Stage ``s``'s inverse bounds with the official ratio of that stage."""
        return inverse_bounds(out.depth, out.hypotheses, self.ratios[s])


@pytest.fixture(scope="module", params=FIXTURES)
def fx(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Fixture:
    folder = fixture_dir(request.param)
    from mvskit.kernel.registry import Registry, use_registry

    with use_registry(Registry.from_entry_points(strict=True, disable="")):
        return Fixture(folder, tmp_path_factory.mktemp("mvster"))


def _violations(kind: str, mine: Tensor, ref: Tensor, fx: Fixture) -> float:
    """Fraction of the elements outside the end-to-end tolerance."""
    diff = (mine.double() - ref.double()).abs()
    if kind in PROB_KEYS:
        return (diff > fx.e2e["prob_atol"]).double().mean().item()
    return (diff > fx.e2e["depth_rtol"] * ref.double().abs()).double().mean().item()


def test_end_to_end(fx: Fixture) -> None:
    with torch.inference_mode():
        out = fx.network(fx.batch)
    H, W = fx.batch.image_size
    pairs: list[tuple[str, str, Tensor, Tensor]] = []
    for s, key in enumerate(fx.keys):
        st = out.stages[s]
        inv_min, inv_max = fx.bounds(s, st)
        mine = {
            "depth": st.depth,
            "hypo_depth": st.hypotheses,
            "attn_weight": st.prob,
            "photometric_confidence": upsample_confidence(st.confidence, (H, W)),
            "inverse_min_depth": inv_min,
            "inverse_max_depth": inv_max,
        }
        pairs += [(f"{key}.{n}", n, v, fx.outputs[key][n]) for n, v in mine.items()]
    # the top level aliases the last stage
    mine |= {"depth": out.depth, "photometric_confidence": out.confidence}
    pairs += [(n, n, mine[n], v) for n, v in fx.outputs.items() if isinstance(v, Tensor)]
    report = []
    for name, kind, value, ref in pairs:
        assert value.shape == ref.shape, f"{name}: {tuple(value.shape)} vs {tuple(ref.shape)}"
        frac = _violations(kind, value, ref, fx)
        if frac > fx.e2e["max_violation_fraction"]:
            report.append(f"{name}: {frac:.3%}")
    assert not report, (
        f"more than {fx.e2e['max_violation_fraction']:.0%} of the elements outside "
        f"tolerance: {', '.join(report)}"
    )


def _teacher(fx: Fixture, s: int) -> StageOutput | None:
    return teacher_output(fx.outputs, fx.keys, s)


def _run_stage(fx: Fixture, stage: int) -> StageOutput:
    net = fx.network
    with torch.inference_mode():
        feats = net.extract_features(fx.batch.images)
        ctx = net.stage_context(stage, fx.batch, _teacher(fx, stage))
        hyp = fx.outputs[fx.keys[stage]]["hypo_depth"]
        return net.forward_stage(stage, feats[stage], ctx, hypotheses=hyp)


@pytest.mark.parametrize("stage", [0, 1, 2, 3])
def test_stage_with_official_hypotheses(fx: Fixture, stage: int) -> None:
    if stage >= len(fx.keys):
        pytest.skip(f"fixture has {len(fx.keys)} stages")
    key = fx.keys[stage]
    ref = fx.outputs[key]
    out = _run_stage(fx, stage)
    H, W = fx.batch.image_size
    atol = fx.tf["prob_atol"]
    torch.testing.assert_close(out.prob, ref["attn_weight"], atol=atol, rtol=0, msg=key)
    conf = upsample_confidence(out.confidence, (H, W))
    torch.testing.assert_close(conf, ref["photometric_confidence"], atol=atol, rtol=0, msg=key)
    ties = near_tie(ref["attn_weight"], fx.tf["tie_margin"])
    wrong = (out.depth != ref["depth"]) & ~ties
    assert not wrong.any(), f"{key}.depth: {int(wrong.sum())} non-tie pixels differ"
    agree = out.depth == ref["depth"]
    rtol = fx.tf["inverse_depth_rtol"]
    for name, value in zip(("inverse_min_depth", "inverse_max_depth"), fx.bounds(stage, out)):
        bad = ((value - ref[name]).abs() > rtol * ref[name].abs()) & agree
        assert not bad.any(), f"{key}.{name}: {int(bad.sum())} pixels outside rtol {rtol}"


_MID = re.compile(r"^(fpn_ref_view|regularizer)/stage(\d+)(?:/(cost_volume|reg_logits))?$")


def test_intermediates(fx: Fixture) -> None:
    """FPN reference features, cost volumes and logits, teacher-forced (when shipped)."""
    if fx.intermediates is None:
        pytest.skip("fixture ships no intermediates.pt")
    net = fx.network
    with torch.inference_mode():
        feats = net.extract_features(fx.batch.images)
    captured: dict[str, Tensor] = {}
    for s in range(len(fx.keys)):
        captured[f"fpn_ref_view/stage{s + 1}"] = feats[s][:, 0]
        hooks = [
            net.aggregators[s].register_forward_hook(
                lambda _m, _i, o, s=s: captured.__setitem__(
                    f"regularizer/stage{s + 1}/cost_volume", o.volume.clone()
                )
            ),
            net.regularizers[s].register_forward_hook(
                lambda _m, _i, o, s=s: captured.__setitem__(
                    f"regularizer/stage{s + 1}/reg_logits", o.clone()
                )
            ),
        ]
        try:
            _run_stage(fx, s)
        finally:
            for h in hooks:
                h.remove()
    compared = 0
    for name, ref in fx.intermediates.items():
        if not _MID.match(name) or name not in captured:
            continue
        mine = captured[name].reshape(ref.shape)
        err = (mine - ref).abs().max().item()
        scale = ref.abs().max().item()
        assert err <= fx.mid_factor * scale, f"{name}: max error {err:.3e} vs scale {scale:.3e}"
        compared += 1
    assert compared, f"no known intermediate in {sorted(fx.intermediates)[:5]}"


def test_parameter_count(fx: Fixture) -> None:
    official = parameter_count(fx.state, drop_prefixes=("mono_depth_decoder.",))
    assert sum(p.numel() for p in fx.network.parameters()) == official


def test_key_map_covers_the_manifest(fx: Fixture) -> None:
    """Every official key (and every key of a ``--mono`` checkpoint) maps to exactly one
    mvskit key of the same shape; the mono keys are dropped."""
    from mvskit_baselines.mvster.convert import KEY_MAP

    manifest = _find(fx.folder, "state_dict_manifest.json")
    if manifest is None:
        pytest.skip("fixture ships no state_dict_manifest.json")
    data = json.loads(manifest.read_text())
    ours = fx.network.state_dict()
    targets = []
    for entry in data["keys"]:
        new = KEY_MAP.map_key(entry["key"])
        assert new is not None, f"{entry['key']} is dropped"
        assert new in ours, f"{entry['key']} -> {new}: not an mvskit key"
        assert list(ours[new].shape) == entry["shape"], f"{entry['key']}: shape"
        targets.append(new)
    assert len(set(targets)) == len(targets) == len(ours)
    for entry in data.get("extra_keys_in_checkpoints_trained_with_mono", {}).get("keys", []):
        assert KEY_MAP.map_key(entry["key"]) is None
        assert KEY_MAP.map_key("module." + entry["key"]) is None


def test_mono_checkpoint_converts_with_a_notice(fx: Fixture, tmp_path: Path) -> None:
    """A checkpoint trained with the monocular branch (and saved from DataParallel) loads
    into the same network, dropping the branch with a notice."""
    manifest = _find(fx.folder, "state_dict_manifest.json")
    extra = json.loads(manifest.read_text()) if manifest else {}
    mono = extra.get("extra_keys_in_checkpoints_trained_with_mono", {}).get("keys", [])
    if not mono:
        pytest.skip("manifest lists no mono keys")
    state = {f"module.{k}": v for k, v in fx.state.items()}
    for entry in mono:
        state[f"module.{entry['key']}"] = torch.zeros(entry["shape"])
    src = tmp_path / "mono.ckpt"
    torch.save({"epoch": 3, "model": state, "optimizer": {}}, src)
    out, notices = convert_checkpoint("mvster-official", src, tmp_path / "mvskit.ckpt")
    assert len(notices) == 1 and f"dropped {len(mono)} keys" in notices[0]
    net = mvskit.load_network(out)
    for k, v in net.state_dict().items():
        torch.testing.assert_close(v, fx.network.state_dict()[k], rtol=0, atol=0, msg=k)
