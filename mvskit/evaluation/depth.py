"""Depth-map metrics: mean absolute error (ade) and threshold error rates (tde).

Convention: errors are absolute z-depth differences in the dataset's unit (DTU: mm). A
pixel is valid where the mask is true (a float mask counts above 0.5) and the ground
truth is finite. Every metric is computed per image and then averaged over images (the
official ICG-MVSNet / MVSNet test aggregation), not pooled over all pixels; an image
without a valid pixel is left out of the average.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

DEFAULT_THRESHOLDS: tuple[float, ...] = (1, 2, 4, 8, 16)


def threshold_key(threshold: float) -> str:
    """The result key of ``tde(threshold)``: ``tde_2`` for 2 or 2.0, ``tde_0.5`` for 0.5."""
    value = float(threshold)
    return f"tde_{int(value)}" if value.is_integer() else f"tde_{value:g}"


def _as_images(t: Tensor, name: str) -> Tensor:
    if not isinstance(t, Tensor):
        raise TypeError(f"{name}: expected a torch.Tensor, got {type(t).__name__}")
    if t.dim() == 2:
        return t.unsqueeze(0)
    if t.dim() == 4 and t.shape[1] == 1:
        return t[:, 0]
    if t.dim() == 3:
        return t
    raise ValueError(
        f"{name}: expected shape (H, W), (B, H, W) or (B, 1, H, W), got {tuple(t.shape)}"
    )


def _check_thresholds(thresholds: Sequence[float]) -> tuple[float, ...]:
    values = tuple(float(x) for x in thresholds)
    bad = [x for x in values if not x >= 0]
    if bad:
        raise ValueError(f"thresholds must be non-negative numbers, got {list(thresholds)!r}")
    return values


def depth_metrics_per_image(
    pred: Tensor, gt: Tensor, mask: Tensor, thresholds: Sequence[float] = DEFAULT_THRESHOLDS
) -> dict[str, Tensor]:
    """Per-image metrics.

    Args:
        pred: :math:`(B, H, W)` (or :math:`(H, W)`, :math:`(B, 1, H, W)`) estimated depth.
        gt: ground-truth depth, same shape.
        mask: validity, same shape; bool, or float where values above 0.5 are valid.
        thresholds: the X of ``tde(X)``, in depth units.

    Returns:
        ``{"ade": (B,), "tde_<X>": (B,) ..., "valid": (B,)}`` float64 tensors: the mean
        absolute error, the percentage (0-100) of valid pixels whose absolute error is
        strictly above X, and the number of valid pixels. Images without a valid pixel
        have NaN metrics.
    """
    values = _check_thresholds(thresholds)
    p, g, m = _as_images(pred, "pred"), _as_images(gt, "gt"), _as_images(mask, "mask")
    if p.shape != g.shape or p.shape != m.shape:
        raise ValueError(
            f"pred, gt and mask must have the same shape, got {tuple(pred.shape)}, "
            f"{tuple(gt.shape)} and {tuple(mask.shape)}"
        )
    valid = m if m.dtype == torch.bool else m > 0.5
    valid = valid & torch.isfinite(g)
    err = (p.to(torch.float64) - g.to(torch.float64)).abs()
    err = torch.where(valid, err, torch.zeros_like(err))
    count = valid.flatten(1).sum(1).to(torch.float64)
    denom = count.clamp_min(1)
    empty = count == 0
    nan = torch.full_like(count, float("nan"))
    out = {"ade": torch.where(empty, nan, err.flatten(1).sum(1) / denom)}
    for x in values:
        above = (valid & (err > x)).flatten(1).sum(1).to(torch.float64)
        out[threshold_key(x)] = torch.where(empty, nan, 100.0 * above / denom)
    out["valid"] = count
    return out


def depth_metrics(
    pred: Tensor, gt: Tensor, mask: Tensor, thresholds: Sequence[float] = DEFAULT_THRESHOLDS
) -> dict[str, float]:
    """Depth metrics of a batch, averaged over its images.

    >>> import torch
    >>> gt = torch.full((1, 2, 2), 500.0)
    >>> pred = gt + torch.tensor([[[0.5, 3.0], [0.0, 20.0]]])
    >>> m = depth_metrics(pred, gt, torch.ones_like(gt, dtype=torch.bool))
    >>> m["ade"], m["tde_2"], m["tde_16"]
    (5.875, 50.0, 25.0)

    Args:
        pred, gt, mask, thresholds: as :func:`depth_metrics_per_image`.

    Returns:
        ``{"ade": float, "tde_<X>": float ..., "images": int}``; ``ade`` in depth units,
        ``tde_<X>`` in percent, ``images`` the number of images that had valid pixels.
        With no valid pixel at all the metrics are NaN and ``images`` is 0.
    """
    per_image = depth_metrics_per_image(pred, gt, mask, thresholds)
    return summarize_depth_metrics(per_image)


def summarize_depth_metrics(per_image: dict[str, Tensor]) -> dict[str, float]:
    """Averages :func:`depth_metrics_per_image` results over the images that have valid
    pixels (concatenate several batches' results first to average over a dataset)."""
    used = per_image["valid"] > 0
    out: dict[str, float] = {}
    for key, value in per_image.items():
        if key == "valid":
            continue
        out[key] = float(value[used].mean()) if bool(used.any()) else float("nan")
    out["images"] = int(used.sum())
    return out


class DepthMetricsMeter:
    """Accumulates per-image depth metrics over batches (a dataset's mean of per-image
    values, as the official test scripts report them).

    >>> meter = DepthMetricsMeter()
    >>> meter.update(pred, gt, mask)  # doctest: +SKIP
    >>> meter.compute()  # doctest: +SKIP
    """

    def __init__(self, thresholds: Sequence[float] = DEFAULT_THRESHOLDS) -> None:
        self.thresholds = _check_thresholds(thresholds)
        self._parts: list[dict[str, Tensor]] = []

    def update(self, pred: Tensor, gt: Tensor, mask: Tensor) -> dict[str, float]:
        """Adds a batch; returns that batch's own averages."""
        with torch.no_grad():
            per_image = depth_metrics_per_image(pred, gt, mask, self.thresholds)
        per_image = {k: v.detach().cpu() for k, v in per_image.items()}
        self._parts.append(per_image)
        return summarize_depth_metrics(per_image)

    def compute(self) -> dict[str, float]:
        """The averages over every image added so far."""
        if not self._parts:
            keys = ["ade", *(threshold_key(x) for x in self.thresholds)]
            return {**{k: float("nan") for k in keys}, "images": 0}
        merged = {k: torch.cat([p[k] for p in self._parts]) for k in self._parts[0]}
        return summarize_depth_metrics(merged)

    def reset(self) -> None:
        self._parts.clear()
