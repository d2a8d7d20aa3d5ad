"""Scoring depth maps and point clouds the way the benchmarks do (see docs/evaluation.md).

- :func:`depth_metrics`: ade and tde(X) of depth maps against ground truth;
- :func:`dtu_eval`: DTU accuracy, completeness and overall (mm);
- :func:`tnt_eval`: Tanks and Temples precision, recall and F-score;
- :func:`thin_points`: the DTU protocol's greedy minimum-spacing thinning.
"""

from mvskit.evaluation.depth import (
    DEFAULT_THRESHOLDS,
    DepthMetricsMeter,
    depth_metrics,
    depth_metrics_per_image,
    summarize_depth_metrics,
    threshold_key,
)
from mvskit.evaluation.dtu import DTUResult, DTUScanFiles, ObsMask, dtu_eval, load_plane
from mvskit.evaluation.thinning import thin_points, thinning_order
from mvskit.evaluation.tnt import SCENE_TAU, TnTResult, TnTSceneFiles, tnt_eval

__all__ = [
    "DEFAULT_THRESHOLDS",
    "SCENE_TAU",
    "DTUResult",
    "DTUScanFiles",
    "DepthMetricsMeter",
    "ObsMask",
    "TnTResult",
    "TnTSceneFiles",
    "depth_metrics",
    "depth_metrics_per_image",
    "dtu_eval",
    "load_plane",
    "summarize_depth_metrics",
    "thin_points",
    "thinning_order",
    "threshold_key",
    "tnt_eval",
]
