"""Why a fusion kept no points, and which settings to try.

:func:`fuse_to_ply` collects, per reference view, the confidence of the pixels with a
depth and the fractions passing the photometric test (confidence above the threshold),
the geometric test (enough sources agree) and both; when the cloud is empty,
:func:`empty_cloud_hint` turns them into a message with the numbers and the ``--set``
overrides that would let points through (a briefly trained network is rarely confident
enough for the official thresholds).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from torch import Tensor


@dataclass
class FusionStatistics:
    """What the fusion of a scene saw, accumulated over its reference views."""

    confidences: list[np.ndarray] = field(default_factory=list)
    photo: list[float] = field(default_factory=list)
    geo: list[float] = field(default_factory=list)
    final: list[float] = field(default_factory=list)

    def add(
        self, depth: Tensor, confidence: Tensor, photo: Tensor, geo: Tensor, final: Tensor
    ) -> None:
        d, c = depth.reshape(-1), confidence.reshape(-1)
        if d.numel() > 4 * 4096:  # a sample of the pixels is enough for percentiles
            step = d.numel() // (4 * 4096)
            d, c = d[::step], c[::step]
        valid = (d > 0) & d.isfinite()
        values = c[valid].float().cpu().numpy()
        if values.size > 4096:
            values = values[:: values.size // 4096]
        self.confidences.append(values)
        for into, mask in ((self.photo, photo), (self.geo, geo), (self.final, final)):
            into.append(float(mask.float().mean()))

    def percentiles(self) -> dict[str, float] | None:
        values = np.concatenate(self.confidences) if self.confidences else np.zeros(0)
        values = values[np.isfinite(values)]
        if values.size == 0:
            return None
        q = np.percentile(values, [50, 90, 99])
        return {"median": float(q[0]), "p90": float(q[1]), "p99": float(q[2])}


def _fmt(value: float) -> str:
    return f"{value:.3g}"


def empty_cloud_hint(stats: FusionStatistics, fuser: Any) -> str:
    """The message for a fusion that kept no points (see the module docstring)."""
    config = fuser.config
    name = fuser.component_name()
    views = len(stats.photo)
    if views == 0:
        return f"{name} fused no reference view (no view has sources to check against)"
    mean = lambda values: sum(values) / len(values)  # noqa: E731
    photo, geo = mean(stats.photo), mean(stats.geo)
    parts = [f"{name} kept no points from {views} view(s)"]
    q = stats.percentiles()
    threshold = getattr(config, "conf", None)
    if q is None:
        parts.append("no pixel has a positive depth: the depth maps are empty")
        return "; ".join(parts)
    parts.append(
        f"confidence of the pixels with a depth: median {_fmt(q['median'])}, 90th "
        f"percentile {_fmt(q['p90'])}, 99th {_fmt(q['p99'])}"
        + (f" (threshold conf={_fmt(threshold)})" if threshold is not None else "")
    )
    parts.append(
        f"{100 * photo:.1f}% of pixels pass the photometric test, {100 * geo:.1f}% the "
        f"geometric one"
    )
    suggestions = []
    if threshold is not None and photo < 0.01:
        suggestions.append(f"conf={_fmt(max(0.0, float(np.floor(q['median'] * 100) / 100)))}")
    if photo >= 0.01 or not suggestions:
        if hasattr(config, "min_views"):
            suggestions.append(f"min_views={max(1, int(config.min_views) // 2)}")
        if hasattr(config, "dist_base"):
            suggestions.append(f"dist_base={_fmt(2 * float(config.dist_base))}")
        if hasattr(config, "rel_diff_base"):
            suggestions.append(f"rel_diff_base={_fmt(10 * float(config.rel_diff_base))}")
    if suggestions:
        sets = " ".join(f"--set {s}" for s in suggestions)
        parts.append(
            f"try {sets} (a briefly trained network is rarely as confident as the "
            f"official thresholds assume; docs/fusion.md)"
        )
    return "; ".join(parts)
