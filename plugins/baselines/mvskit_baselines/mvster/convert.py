"""Conversion of official MVSTER checkpoints (``JeffWang987/MVSTER``).

The official container is ``{"epoch", "model": state_dict, "optimizer"}``; only ``model``
is used. :data:`KEY_MAP` is the complete table from official names to mvskit names (a test
checks it against the official key manifest). A model trained with ``--mono`` carries 24
``mono_depth_decoder.*`` keys of a training-only branch whose loss weight is 0; they are
dropped with a notice. A ``module.`` prefix (DataParallel) is accepted.

Widths that the weights determine (FPN base width, correlation groups and regularizer
widths per stage) are read off the state dict; everything else comes from the ``mvster``
preset.
"""

from __future__ import annotations

from typing import Any

from mvskit.network import (
    CheckpointError,
    ConvertedCheckpoint,
    KeyMap,
    OfficialOrigin,
    converted_checkpoint,
    official_state_dict,
)
from mvskit_baselines.official import stage_indices, weight_shape

KEY_MAP = KeyMap(
    rules=[
        # feature pyramid: same layer names as mvskit.nn.FPN4
        (r"feature\.(conv[0-3]\.[0-2]\.(?:conv|bn)\..+)", r"feature.fpn.\1"),
        (r"feature\.((?:inner[1-3]|out[1-4])\.(?:weight|bias))", r"feature.fpn.\1"),
        # reg2d per stage; the official deconvolutions are Sequential(ConvTranspose3d, BN)
        (r"reg\.(\d+)\.(conv[0-6])\.((?:conv|bn)\..+)", r"regularizers.\1.net.\2.\3"),
        (r"reg\.(\d+)\.(conv(?:7|9|11))\.0\.weight", r"regularizers.\1.net.\2.conv.weight"),
        (r"reg\.(\d+)\.(conv(?:7|9|11))\.1\.(.+)", r"regularizers.\1.net.\2.bn.\3"),
        (r"reg\.(\d+)\.prob\.(weight|bias)", r"regularizers.\1.net.prob.\2"),
    ],
    drop=[
        (
            r"mono_depth_decoder\..+",
            "MVSTER's monocular depth branch: training only, weight 0 in the official loss",
        )
    ],
)

#: The preset describing the official DTU configuration.
DEFAULT_PRESET = "mvster"

#: Where converted weights come from, for the model card.
ORIGIN = OfficialOrigin(
    "MVSTER", "https://github.com/JeffWang987/MVSTER", "train_mvs4.py (official training container)"
)


def convert_official(checkpoint: Any) -> ConvertedCheckpoint:
    """Maps an official MVSTER checkpoint onto the ``mvster`` preset."""
    state = official_state_dict(checkpoint, "the MVSTER checkpoint")
    names = {k.removeprefix("module.") for k in state}
    if not any(k.startswith("reg.") for k in names) or any(
        k.startswith("cross_view_net.") for k in names
    ):
        raise CheckpointError(
            "not an MVSTER checkpoint: expected feature.* and reg.<stage>.* weights and no "
            "cross_view_net.* (that is ICG-MVSNet: use --from icg-official)"
        )
    stages = stage_indices(names, "reg", "MVSTER")
    reg_in = [weight_shape(state, f"reg.{s}.conv0.conv.weight", "MVSTER") for s in stages]
    fpn_width = weight_shape(state, "feature.conv0.0.conv.weight", "MVSTER")[0]
    overrides = [
        f"model.feature.base_channels={fpn_width}",
        f"model.aggregator.groups={[shape[1] for shape in reg_in]}",
        f"model.regularizer.base_channels={[shape[0] for shape in reg_in]}",
    ]
    return converted_checkpoint(
        checkpoint, state, KEY_MAP, DEFAULT_PRESET, overrides, origin=ORIGIN
    )
