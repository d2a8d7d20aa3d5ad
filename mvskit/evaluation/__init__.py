"""Scoring depth maps and point clouds the way the benchmarks do (see docs/evaluation.md).

- :func:`depth_metrics`: ade and tde(X) of depth maps against ground truth;
- :func:`dtu_eval`: DTU accuracy, completeness and overall (mm);
- :func:`tnt_eval`: Tanks and Temples precision, recall and F-score;
- :func:`thin_points`: the DTU protocol's greedy minimum-spacing thinning;
- :func:`depth_metrics_by_region`, :func:`read_phenomenon_masks`: depth metrics per
  phenomenon region of a synthetic scan (:data:`PHENOMENA`).
"""

import importlib
from typing import Any

from mvskit.evaluation.depth import (
    DEFAULT_THRESHOLDS,
    DepthMetricsMeter,
    depth_metrics,
    depth_metrics_per_image,
    summarize_depth_metrics,
    threshold_key,
)
from mvskit.evaluation.phenomena import PHENOMENA, depth_metrics_by_region, read_phenomenon_masks

# the point-cloud evaluators need scipy and open3d: imported on first use
_LAZY = {
    "DTUResult": "mvskit.evaluation.dtu",
    "DTUScanFiles": "mvskit.evaluation.dtu",
    "ObsMask": "mvskit.evaluation.dtu",
    "dtu_eval": "mvskit.evaluation.dtu",
    "load_plane": "mvskit.evaluation.dtu",
    "thin_points": "mvskit.evaluation.thinning",
    "thinning_order": "mvskit.evaluation.thinning",
    "SCENE_TAU": "mvskit.evaluation.tnt",
    "TnTResult": "mvskit.evaluation.tnt",
    "TnTSceneFiles": "mvskit.evaluation.tnt",
    "tnt_eval": "mvskit.evaluation.tnt",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'mvskit.evaluation' has no attribute {name!r}")


__all__ = [
    "DEFAULT_THRESHOLDS",
    "PHENOMENA",
    "SCENE_TAU",
    "DTUResult",
    "DTUScanFiles",
    "DepthMetricsMeter",
    "ObsMask",
    "TnTResult",
    "TnTSceneFiles",
    "depth_metrics",
    "depth_metrics_by_region",
    "depth_metrics_per_image",
    "dtu_eval",
    "load_plane",
    "read_phenomenon_masks",
    "summarize_depth_metrics",
    "thin_points",
    "thinning_order",
    "threshold_key",
    "tnt_eval",
]
