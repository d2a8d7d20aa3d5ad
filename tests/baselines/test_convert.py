"""The official-checkpoint converters: round trips, notices and errors, also through the
installed ``mvskit`` command."""

from __future__ import annotations

import contextlib
import io
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from mvskit_baselines.geomvsnet.convert import KEY_MAP as GEO_MAP
from mvskit_baselines.mvster.convert import KEY_MAP as MVSTER_MAP

import mvskit
from mvskit.network.checkpoint import CheckpointError, convert_checkpoint, load_checkpoint

MVSKIT = str(Path(sys.executable).with_name("mvskit"))
MONO_KEYS = {
    "mono_depth_decoder.convblocks.0.conv.weight": (32, 64, 3, 3),
    "mono_depth_decoder.convblocks.0.bn.running_mean": (32,),
    "mono_depth_decoder.conv3x3.2.bias": (1,),
}


def _official_mvster_key(key: str) -> str:
    """The official MVSTER name of an mvskit key (the key map's inverse, written out)."""
    if key.startswith("feature.fpn."):
        return "feature." + key.removeprefix("feature.fpn.")
    m = re.fullmatch(r"regularizers\.(\d+)\.net\.(conv(?:7|9|11))\.(conv|bn)\.(.+)", key)
    if m:
        return f"reg.{m[1]}.{m[2]}.{0 if m[3] == 'conv' else 1}.{m[4]}"
    m = re.fullmatch(r"regularizers\.(\d+)\.net\.(.+)", key)
    assert m, key
    return f"reg.{m[1]}.{m[2]}"


def _official_mvster(groups=(8, 8, 4, 4), seed=0) -> dict[str, torch.Tensor]:
    torch.manual_seed(seed)
    net = mvskit.build_network("mvster", [f"model.aggregator.groups={list(groups)}"])
    return {_official_mvster_key(k): v.clone() for k, v in net.state_dict().items()}


def test_mvster_round_trip_with_mono_keys_and_module_prefix(tmp_path: Path) -> None:
    state = _official_mvster()
    official = {f"module.{k}": v for k, v in state.items()}
    official |= {f"module.{k}": torch.ones(s) for k, s in MONO_KEYS.items()}
    torch.save({"epoch": 7, "model": official, "optimizer": {}}, tmp_path / "mvster.ckpt")
    out, notices = convert_checkpoint(
        "mvster-official", tmp_path / "mvster.ckpt", tmp_path / "out.ckpt"
    )
    assert notices == [
        f"dropped {len(MONO_KEYS)} keys (MVSTER's monocular depth branch: "
        f"training only, weight 0 in the official loss), e.g. "
        f"module.{next(iter(MONO_KEYS))}"
    ]
    data = load_checkpoint(out)
    assert (
        data["meta"]["official_epoch"] == 7 and data["meta"]["converted_from"] == "mvster-official"
    )
    net = mvskit.load_network(out)
    for key, value in net.state_dict().items():
        assert torch.equal(value, state[_official_mvster_key(key)]), key


def test_mvster_widths_are_read_off_the_weights(tmp_path: Path) -> None:
    torch.save({"model": _official_mvster(groups=(4, 8, 2, 2))}, tmp_path / "g.ckpt")
    out, _ = convert_checkpoint("mvster-official", tmp_path / "g.ckpt", tmp_path / "o.ckpt")
    assert load_checkpoint(out)["config"]["model"]["aggregator"]["groups"] == [4, 8, 2, 2]


def test_every_mvster_key_maps_to_exactly_one_network_key() -> None:
    net = mvskit.build_network("mvster")
    official = _official_mvster()
    mapped = [MVSTER_MAP.map_key(k) for k in official]
    assert sorted(mapped) == sorted(net.state_dict())  # type: ignore[type-var]
    with pytest.raises(CheckpointError, match="matches no rule"):
        MVSTER_MAP.map_key("feature.conv9.0.conv.weight")


GEO_EXAMPLES = {  # official name -> (mvskit name, shape from the official manifest)
    "FeatureNet.out1.weight": ("feature.fine.out1.weight", (64, 64, 1, 1)),
    "CoarestFeatureNet.inner2.bias": ("feature.coarse.inner2.bias", (64,)),
    "CoarestFeatureNet.conv1.0.conv.weight": ("feature.coarse.conv1.0.conv.weight", (16, 8, 5, 5)),
    "GeoFeatureFusionNet.rgb_decoder_layer0.0.weight": (
        "shared.geo_fusion.rgb_dec1.conv.weight",
        (32, 16, 3, 3),
    ),
    "GeoFeatureFusionNet.depth_layer3.downsample.1.running_var": (
        "shared.geo_fusion.depth_enc.2.shortcut_bn.running_var",
        (64,),
    ),
    "GeoFeatureFusionNet.depth_layer5.conv1.weight": (
        "shared.geo_fusion.depth_enc.4.conv1.weight",
        (256, 257, 3, 3),
    ),
    "GeoFeatureFusionNet.rgbdepth_decoder_stage1.0.weight": (
        "shared.geo_fusion.tails.0.merge.conv.weight",
        (32, 32, 5, 5),
    ),
    "GeoFeatureFusionNet.final_decoder_stage3.1.bias": (
        "shared.geo_fusion.tails.2.out.bn.bias",
        (8,),
    ),
    "RegNet_stages.1.encoder_layer5.conv2.weight": (
        "regularizers.1.net.encoder.4.conv2.weight",
        (256, 257, 1, 3, 3),
    ),
    "RegNet_stages.0.encoder_layer1.downsample.0.weight": (
        "regularizers.0.net.encoder.0.shortcut_conv.weight",
        (16, 8, 1, 3, 3),
    ),
    "RegNet_stages.1.decoder_layer.0.weight": (
        "regularizers.1.net.decoder.4.conv.weight",
        (16, 8, 1, 5, 5),
    ),
    "RegNet_stages.3.decoder_layer4.1.running_mean": (
        "regularizers.3.net.decoder.0.bn.running_mean",
        (128,),
    ),
    "RegNet_stages.0.prob.0.weight": ("regularizers.0.net.prob.conv.weight", (8, 1, 1, 3, 3)),
}


def test_geomvsnet_key_map_examples() -> None:
    """Representative official names map to the mvskit keys of the official shapes (the
    complete manifest is checked in the parity tests)."""
    ours = mvskit.build_network("geomvsnet").state_dict()
    assert len(ours) == 968
    for official, (key, shape) in GEO_EXAMPLES.items():
        assert GEO_MAP.map_key(official) == key
        assert GEO_MAP.map_key(f"module.{official}") == key
        assert tuple(ours[key].shape) == shape, key
    with pytest.raises(CheckpointError, match="matches no rule"):
        GEO_MAP.map_key("GeoFeatureFusionNet.rgb_encoder_layer6.conv1.weight")


@pytest.mark.parametrize("fmt", ["mvster-official", "geomvsnet-official"])
def test_a_file_that_is_not_a_checkpoint_is_named(fmt: str, tmp_path: Path) -> None:
    bad = tmp_path / "notes.txt"
    bad.write_text("not a checkpoint")
    with pytest.raises(CheckpointError, match=r"notes\.txt is not a PyTorch checkpoint"):
        convert_checkpoint(fmt, bad, tmp_path / "out.ckpt")
    assert not (tmp_path / "out.ckpt").exists()


class Payload:
    """Any class: pickled objects other than tensors and containers are refused."""


def test_checkpoints_load_with_weights_only(tmp_path: Path) -> None:
    torch.save({"model": _official_mvster(), "extra": Payload()}, tmp_path / "p.ckpt")
    with pytest.raises(CheckpointError, match="weights_only=True"):
        convert_checkpoint("mvster-official", tmp_path / "p.ckpt", tmp_path / "out.ckpt")


def test_the_wrong_converter_says_what_the_file_is(tmp_path: Path) -> None:
    torch.save({"model": _official_mvster()}, tmp_path / "mvster.ckpt")
    with pytest.raises(CheckpointError, match="not a GeoMVSNet checkpoint"):
        convert_checkpoint("geomvsnet-official", tmp_path / "mvster.ckpt", tmp_path / "o.ckpt")
    icg_like = {"cross_view_net.output1.weight": torch.zeros(1), **_official_mvster()}
    torch.save({"model": icg_like}, tmp_path / "icg.ckpt")
    with pytest.raises(CheckpointError, match="--from icg-official"):
        convert_checkpoint("mvster-official", tmp_path / "icg.ckpt", tmp_path / "o.ckpt")
    assert not (tmp_path / "o.ckpt").exists()


def test_a_truncated_mvster_checkpoint_names_the_missing_weight(tmp_path: Path) -> None:
    state = {k: v for k, v in _official_mvster().items() if not k.startswith("reg.3.")}
    torch.save({"model": state}, tmp_path / "short.ckpt")
    with pytest.raises(CheckpointError, match=r"stages \[0, 1, 2\] \(reg.<i>\)"):
        convert_checkpoint("mvster-official", tmp_path / "short.ckpt", tmp_path / "o.ckpt")


def _main(*args: str) -> tuple[int, str, str]:
    """``mvskit ARGS`` in this process (the ``main`` the entry point calls)."""
    from mvskit.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(args))
    return code, out.getvalue(), err.getvalue()


def test_convert_through_the_installed_command(tmp_path: Path) -> None:
    official = _official_mvster() | {k: torch.ones(s) for k, s in MONO_KEYS.items()}
    torch.save({"epoch": 1, "model": official}, tmp_path / "mvster.ckpt")
    proc = subprocess.run(
        [
            MVSKIT,
            "convert",
            "--from",
            "mvster-official",
            str(tmp_path / "mvster.ckpt"),
            str(tmp_path / "mvskit.ckpt"),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert "notice: dropped 3 keys" in proc.stdout and "wrote" in proc.stdout
    assert mvskit.load_network(tmp_path / "mvskit.ckpt").config.name == "mvster"
    code, out, _ = _main("convert", "--list")
    assert code == 0 and "mvster-official" in out and "geomvsnet-official" in out
    assert "mvskit-baselines" in out
    code, _, err = _main(
        "convert",
        "--from",
        "geomvsnet-official",
        str(tmp_path / "mvster.ckpt"),
        str(tmp_path / "x.ckpt"),
    )
    assert code == 4 and "not a GeoMVSNet checkpoint" in err
    assert not (tmp_path / "x.ckpt").exists()
