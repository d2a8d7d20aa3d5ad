"""Conversion of official GeoMVSNet checkpoints (``doubleZ0108/GeoMVSNet``).

The official container is ``{"epoch", "model": state_dict, "optimizer"}``; only ``model``
is used, and a ``module.`` prefix is accepted. :data:`KEY_MAP` is the complete table from
official names to mvskit names (a test checks it against the official manifest). Official
prefixes and their components:

- ``FeatureNet.*`` -> ``feature.fine.*``, ``CoarestFeatureNet.*`` -> ``feature.coarse.*``
  (``baselines.geo_dual_fpn``; the unused layers are kept);
- ``GeoFeatureFusionNet.*`` -> ``shared.geo_fusion.*``, the fusion network shared by the
  ``baselines.geo_aggregator`` instances of stages 2-4;
- ``RegNet_stages.<s>.*`` -> ``regularizers.<s>.net.*`` (``baselines.geo_reg2d``).

Correlation groups, the FPN width and which regularizers take a prior are read off the
weights; everything else comes from the ``geomvsnet`` preset.
"""

from __future__ import annotations

import json
import re
from typing import Any

from mvskit.network import (
    ConvertedCheckpoint,
    KeyMap,
    OfficialOrigin,
    converted_checkpoint,
    official_weights,
)
from mvskit_baselines.official import stage_indices, weight_shape

_BN = r"(?:weight|bias|running_mean|running_var|num_batches_tracked)"
_FUSION_SEQ = {  # official Sequential(conv, bn, relu) layers of the fusion network
    "rgb_conv_init": "rgb_init",
    "rgb_decoder_layer4": "rgb_dec4",
    "rgb_decoder_layer2": "rgb_dec2",
    "rgb_decoder_layer0": "rgb_dec1",
    "rgb_decoder_layer": "rgb_dec0",
    "rgb_decoder_output": "rgb_out",
    "depth_conv_init": "depth_init",
    **{f"decoder_layer{k}": f"dec{k}" for k in range(3, 8)},
    **{f"rgbdepth_decoder_stage{k}": f"tails.{k - 1}.merge" for k in (1, 2, 3)},
    **{f"final_decoder_stage{k}": f"tails.{k - 1}.out" for k in (1, 2, 3)},
}
_REG_DECODER = {"decoder_layer4": 0, "decoder_layer3": 1, "decoder_layer2": 2}
_REG_DECODER |= {"decoder_layer1": 3, "decoder_layer": 4}


def _seq(official: str, ours: str) -> list[tuple[str, str]]:
    """Rules for an official ``Sequential(conv, bn, relu)`` named ``official``."""
    o = re.escape(official)
    return [(rf"{o}\.0\.weight", f"{ours}.conv.weight"), (rf"{o}\.1\.({_BN})", rf"{ours}.bn.\1")]


def _block(official: str, ours: str) -> list[tuple[str, str]]:
    """Rules for an official geometry residual block."""
    o = re.escape(official)
    return [
        (rf"{o}\.(conv[12]\.weight|bn[12]\.{_BN})", rf"{ours}.\1"),
        (rf"{o}\.downsample\.0\.weight", f"{ours}.shortcut_conv.weight"),
        (rf"{o}\.downsample\.1\.({_BN})", rf"{ours}.shortcut_bn.\1"),
    ]


def _rules() -> list[tuple[str, str]]:
    rules: list[tuple[str, str]] = []
    for official, ours in (("FeatureNet", "fine"), ("CoarestFeatureNet", "coarse")):
        rules += [
            (rf"{official}\.(conv[0-3]\.[0-2]\.(?:conv\.weight|bn\.{_BN}))", rf"feature.{ours}.\1"),
            (rf"{official}\.((?:inner[1-3]|out[1-4])\.(?:weight|bias))", rf"feature.{ours}.\1"),
        ]
    fusion = "shared.geo_fusion"
    for official, ours in _FUSION_SEQ.items():
        rules += _seq(f"GeoFeatureFusionNet.{official}", f"{fusion}.{ours}")
    for k in range(1, 6):
        rules += _block(f"GeoFeatureFusionNet.rgb_encoder_layer{k}", f"{fusion}.rgb_enc.{k - 1}")
        rules += _block(f"GeoFeatureFusionNet.depth_layer{k}", f"{fusion}.depth_enc.{k - 1}")
    reg = r"RegNet_stages\.(\d+)"
    rules += [
        (rf"{reg}\.conv_init\.(conv\.weight|bn\.{_BN})", r"regularizers.\1.net.conv_init.\2"),
        (rf"{reg}\.encoder_layer([1-5])\.(conv[12]\.weight|bn[12]\.{_BN})", _encoder(r"\3")),
        (rf"{reg}\.encoder_layer([1-5])\.downsample\.0\.weight", _encoder("shortcut_conv.weight")),
        (rf"{reg}\.encoder_layer([1-5])\.downsample\.1\.({_BN})", _encoder(r"shortcut_bn.\3")),
        (rf"{reg}\.prob\.0\.weight", r"regularizers.\1.net.prob.conv.weight"),
        (rf"{reg}\.prob\.1\.({_BN})", r"regularizers.\1.net.prob.bn.\2"),
    ]
    for official, index in _REG_DECODER.items():
        rules += [
            (rf"{reg}\.{official}\.0\.weight", rf"regularizers.\1.net.decoder.{index}.conv.weight"),
            (rf"{reg}\.{official}\.1\.({_BN})", rf"regularizers.\1.net.decoder.{index}.bn.\2"),
        ]
    return rules


def _encoder(tail: str) -> Any:
    def replace(m: re.Match[str]) -> str:
        rest = m.expand(tail)
        return f"regularizers.{m[1]}.net.encoder.{int(m[2]) - 1}.{rest}"

    return replace


KEY_MAP = KeyMap(rules=_rules())  # type: ignore[arg-type]

#: The preset describing the official DTU configuration.
DEFAULT_PRESET = "geomvsnet"

#: Where converted weights come from, for the model card.
ORIGIN = OfficialOrigin(
    "GeoMVSNet",
    "https://github.com/doubleZ0108/GeoMVSNet",
    "train.py (official training container)",
)


def convert_official(checkpoint: Any) -> ConvertedCheckpoint:
    """Maps an official GeoMVSNet checkpoint onto the ``geomvsnet`` preset."""
    state, names = official_weights(checkpoint, "a GeoMVSNet", "GeoFeatureFusionNet.")
    stages = stage_indices(names, "RegNet_stages", "GeoMVSNet")
    reg = [f"RegNet_stages.{s}" for s in stages]
    init = [weight_shape(state, f"{r}.conv_init.conv.weight", "GeoMVSNet") for r in reg]
    first = [weight_shape(state, f"{r}.encoder_layer1.conv1.weight", "GeoMVSNet") for r in reg]
    base = [shape[0] for shape in init]
    prior = [f[1] == b + 1 for f, b in zip(first, base)]  # one prior channel or none
    fpn = weight_shape(state, "FeatureNet.conv0.0.conv.weight", "GeoMVSNet")[0]
    overrides = [
        f"model.feature.base_channels={fpn}",
        f"model.aggregator.groups={[shape[1] for shape in init]}",
        f"model.regularizer.base_channels={base}",
        f"model.regularizer.prior={json.dumps(prior)}",
    ]
    return converted_checkpoint(
        checkpoint, state, KEY_MAP, DEFAULT_PRESET, overrides, origin=ORIGIN
    )
