"""Scoring depth maps and point clouds the way the benchmarks do.

- :func:`depth_metrics`: ade and tde(X) of depth maps against ground truth.
"""

from mvskit.evaluation.depth import (
    DEFAULT_THRESHOLDS,
    DepthMetricsMeter,
    depth_metrics,
    depth_metrics_per_image,
    summarize_depth_metrics,
    threshold_key,
)

__all__ = [
    "DEFAULT_THRESHOLDS",
    "DepthMetricsMeter",
    "depth_metrics",
    "depth_metrics_per_image",
    "summarize_depth_metrics",
    "threshold_key",
]
