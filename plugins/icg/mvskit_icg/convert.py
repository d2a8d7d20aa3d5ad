"""Conversion of official ICG-MVSNet checkpoints (``YuhsiHu/ICG-MVSNet``).

The official container is ``{"epoch", "model": state_dict, "optimizer"}`` as written by
``train_dtu.py``; only ``model`` is used. :data:`KEY_MAP` is the complete table from
official names to mvskit names (a test checks it against the official key manifest).
"""

from __future__ import annotations

from mvskit.network import KeyMap, OfficialOrigin, official_converter


def _minus_one(template: str):
    return lambda m: template.format(int(m[1]) - 1, *m.groups()[1:])


KEY_MAP = KeyMap(
    rules=[
        # feature pyramid
        (r"feature\.(conv[0-3]\.[0-2]\.(?:conv|bn)\..+)", r"feature.fpn.\1"),
        (r"feature\.((?:inner[1-3]|out[1-4])\.(?:weight|bias))", r"feature.fpn.\1"),
        # Intra-View Fusion on the lateral branches: intraview1..3 -> lateral.0..2
        (
            r"feature\.intraview([1-3])\.((?:conv1|bn1|conv_h|conv_w)\..+)",
            _minus_one("feature.fpn.lateral.{}.{}"),
        ),
        # Cross-View Aggregation: the official layer k (1..3) serves stage k+1, i.e. mvskit
        # aggregator index k; conv0_{k-1}c / conv0_{k-1}f are its coarse and fine branches.
        (
            r"cross_view_net\.upsample([1-3])\.((?:conv|bn)\..+)",
            r"aggregators.\1.upsample.\2",
        ),
        (
            r"cross_view_net\.conv0_([0-2])c\.([01]\.(?:conv|bn)\..+)",
            lambda m: f"aggregators.{int(m[1]) + 1}.coarse.{m[2]}",
        ),
        (
            r"cross_view_net\.conv0_([0-2])f\.([01]\.(?:conv|bn)\..+)",
            lambda m: f"aggregators.{int(m[1]) + 1}.fine.{m[2]}",
        ),
        (r"cross_view_net\.output([1-3])\.(weight|bias)", r"aggregators.\1.output.\2"),
        # reg2d per stage
        (
            r"reg\.([0-9]+)\.(conv(?:0|1|2|3|4|5|6))\.((?:conv|bn)\..+)",
            r"regularizers.\1.net.\2.\3",
        ),
        (r"reg\.([0-9]+)\.(conv(?:7|9|11))\.0\.weight", r"regularizers.\1.net.\2.conv.weight"),
        (r"reg\.([0-9]+)\.(conv(?:7|9|11))\.1\.(.+)", r"regularizers.\1.net.\2.bn.\3"),
        (r"reg\.([0-9]+)\.prob\.(weight|bias)", r"regularizers.\1.net.prob.\2"),
    ]
)

#: The preset describing the official DTU configuration the released weights use.
DEFAULT_PRESET = "icg_mvsnet"

#: Where converted weights come from, for the model card.
ORIGIN = OfficialOrigin(
    "ICG-MVSNet",
    "https://github.com/YuhsiHu/ICG-MVSNet",
    "train_dtu.py (official training container)",
)


#: ``mvskit convert --from icg-official``: every setting comes from the preset.
convert_official = official_converter(
    "an ICG-MVSNet", "cross_view_net.", KEY_MAP, DEFAULT_PRESET, ORIGIN
)
