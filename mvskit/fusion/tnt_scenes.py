"""Per-scene fusion settings of ICG-MVSNet on Tanks and Temples.

From the official ``test_tnt_inter_dypcd.py`` and ``test_tnt_adv_dypcd.py`` tables, keyed
by scene name: start level, confidence threshold (on the product of the four stage
confidences; Lighthouse's saved confidence is stage 4 only), pixel base and relative
base of the linear schedule.
"""

from __future__ import annotations

from typing import Any

#: scene -> (start_level, conf, dist_base, rel_diff_base, confidence source)
INTERMEDIATE: dict[str, tuple[int, float, float, float, str]] = {
    "Family": (2, 0.35, 1 / 8, 1 / 1500, "auto"),
    "Francis": (4, 0.40, 1 / 4, 1 / 1500, "auto"),
    "Horse": (2, 0.20, 1 / 2, 1 / 1000, "auto"),
    "Lighthouse": (3, 0.75, 1 / 4, 1 / 1000, "last_stage"),
    "M60": (2, 0.40, 1 / 4, 1 / 1600, "auto"),
    "Panther": (2, 0.30, 1 / 4, 1 / 1500, "auto"),
    "Playground": (3, 0.40, 1 / 4, 1 / 1600, "auto"),
    "Train": (3, 0.40, 1 / 4, 1 / 1600, "auto"),
}

ADVANCED: dict[str, tuple[int, float, float, float, str]] = {
    "Auditorium": (1, 0.10, 1 / 2, 1 / 1000, "auto"),
    "Ballroom": (2, 0.05, 1 / 4, 1 / 1300, "auto"),
    "Courtroom": (1, 0.20, 1 / 4, 1 / 1500, "auto"),
    "Museum": (1, 0.25, 1 / 4, 1 / 1500, "auto"),
    "Palace": (1, 0.15, 1 / 4, 1 / 1500, "auto"),
    "Temple": (1, 0.15, 1 / 4, 1 / 1500, "auto"),
}

SCENES: dict[str, tuple[int, float, float, float, str]] = {**INTERMEDIATE, **ADVANCED}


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
