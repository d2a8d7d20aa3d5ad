"""Per-scene fusion settings of ICG-MVSNet on Tanks and Temples.

From the official ``test_tnt_inter_dypcd.py`` and ``test_tnt_adv_dypcd.py`` tables, kept in
``tnt_scenes.toml`` beside this module and keyed by scene name: start level, confidence
threshold (on the product of the four stage confidences; Lighthouse's saved confidence is
stage 4 only), pixel base and relative base of the linear schedule.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

#: Settings of one scene: (start_level, conf, dist_base, rel_diff_base, confidence source).
SceneSettings = tuple[int, float, float, float, str]


def _read_table(group: str) -> dict[str, SceneSettings]:
    table = tomllib.loads(Path(__file__).with_name("tnt_scenes.toml").read_text())[group]
    return {
        scene: (
            int(row["start_level"]),
            float(row["conf"]),
            1 / row["dist_base_denominator"],
            1 / row["rel_diff_base_denominator"],
            str(row["confidence"]),
        )
        for scene, row in table.items()
    }


#: scene -> settings, for the intermediate and the advanced set (``tnt_scenes.toml``)
INTERMEDIATE: dict[str, SceneSettings] = _read_table("intermediate")
ADVANCED: dict[str, SceneSettings] = _read_table("advanced")
SCENES: dict[str, SceneSettings] = {**INTERMEDIATE, **ADVANCED}


def match_scene(name: str) -> str | None:
    """The official scene a folder name stands for (case-insensitive), or None."""
    by_lower = {s.lower(): s for s in SCENES}
    return by_lower.get(name.strip().lower())


def scene_settings(scene: str) -> dict[str, Any]:
    """The fuser settings of a scene, as config keys."""
    if scene not in SCENES:
        raise ValueError(
            f"unknown Tanks and Temples scene {scene!r}; known scenes: "
            f"{', '.join(SCENES)} (or give start_level, conf, dist_base and rel_diff_base)"
        )
    start, conf, dist, rel, confidence = SCENES[scene]
    return {
        "start_level": start,
        "conf": conf,
        "dist_base": dist,
        "rel_diff_base": rel,
        "confidence": confidence,
    }
