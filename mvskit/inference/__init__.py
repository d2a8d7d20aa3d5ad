"""Inference: depth and confidence maps of every view, in the MVSNet output layout.

- :func:`run_inference`: a network over batches, files under an output folder;
- :class:`MVSNetWriter`: the layout (``depth_est/``, ``confidence/``, ``cams/``,
  ``images/``, ``pair.txt``, ``previews/``);
- :mod:`mvskit.inference.previews`: colour maps and contact sheets.
"""

from mvskit.inference.previews import (
    confidence_preview,
    contact_sheet,
    depth_preview,
    error_preview,
    robust_range,
)
from mvskit.inference.runner import (
    InferenceReport,
    final_confidence,
    peak_rss_bytes,
    run_inference,
    view_results,
)
from mvskit.inference.writer import MVSNetWriter, ViewResult

__all__ = [
    "InferenceReport",
    "MVSNetWriter",
    "ViewResult",
    "confidence_preview",
    "contact_sheet",
    "depth_preview",
    "error_preview",
    "final_confidence",
    "peak_rss_bytes",
    "robust_range",
    "run_inference",
    "view_results",
]
