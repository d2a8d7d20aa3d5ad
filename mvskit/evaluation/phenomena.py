"""Depth metrics per phenomenon region (texture-less, repetitive, occlusion, ...).

A scan made by ``mvskit synth --phenomena ...`` holds one boolean mask per phenomenon and
view beside its depth maps::

    <scan>/masks/<phenomenon>/<view:08d>.png     0/255, at the ground-truth depth's size

(``mvs/scan<k>/`` in the MVSNet layout, ``dtu/Depths_raw/scan<k>/`` in the DTU layout).
:func:`read_phenomenon_masks` reads them; :func:`depth_metrics_by_region` scores a
prediction over all valid pixels and over each region with the metrics of
:mod:`mvskit.evaluation.depth` (per image, then averaged over the images in which the
region has valid pixels). See ``docs/evaluation.md`` and ``docs/synthetic.md``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from mvskit.evaluation.depth import (
    DEFAULT_THRESHOLDS,
    _as_images,
    depth_metrics_per_image,
    summarize_depth_metrics,
)
from mvskit.io import DataError, MissingFileError, pfm_size, read_mask

#: The phenomena a synthetic scan can hold masks for, in their canonical order.
PHENOMENA: tuple[str, ...] = (
    "textureless",
    "repetitive",
    "occlusion",
    "thin",
    "specular",
    "exposure",
)


def phenomenon_mask_path(scan_dir: str | os.PathLike[str], phenomenon: str, view: int) -> Path:
    """``<scan_dir>/masks/<phenomenon>/<view:08d>.png``."""
    return Path(scan_dir) / "masks" / phenomenon / f"{int(view):08d}.png"


def scan_phenomena(scan_dir: str | os.PathLike[str]) -> list[str]:
    """The phenomena (in :data:`PHENOMENA` order) that ``scan_dir`` has a mask folder for."""
    root = Path(scan_dir) / "masks"
    return [p for p in PHENOMENA if (root / p).is_dir()]


def _depth_size(scan_dir: Path, view: int) -> tuple[Path, tuple[int, int]] | None:
    """The scan's ground-truth depth of ``view`` (MVSNet or DTU raw naming) and its size."""
    for path in (scan_dir / "depths" / f"{view:08d}.pfm", scan_dir / f"depth_map_{view:04d}.pfm"):
        if path.is_file():
            return path, pfm_size(path)
    return None


def read_phenomenon_masks(scan_dir: Path, view: int) -> dict[str, np.ndarray]:
    """The phenomenon masks of one view of a scan.

    Args:
        scan_dir: a scan folder holding ``masks/<phenomenon>/<view:08d>.png``.
        view: the view number.

    Returns:
        ``{phenomenon: (H, W) bool}`` for every phenomenon of :data:`PHENOMENA` that the
        scan has a mask folder for (``{}`` when it has none).

    Raises:
        MissingFileError: the scan has a phenomenon's folder but not this view's mask.
        DataError: a mask cannot be decoded, or its size differs from the view's depth map
            (``depths/<view:08d>.pfm`` or ``depth_map_<view:04d>.pfm``, when the scan has
            one) or from the view's other masks.
    """
    scan_dir = Path(scan_dir)
    view = int(view)
    reference = _depth_size(scan_dir, view)
    out: dict[str, np.ndarray] = {}
    for name in scan_phenomena(scan_dir):
        path = phenomenon_mask_path(scan_dir, name, view)
        if not path.is_file():
            raise MissingFileError(path, f"the scan has '{name}' masks but none for view {view}")
        mask = read_mask(path)
        if reference is None:
            reference = (path, (int(mask.shape[0]), int(mask.shape[1])))
        ref_path, (h, w) = reference
        if mask.shape != (h, w):
            raise DataError(
                path,
                f"'{name}' mask is {mask.shape[0]}x{mask.shape[1]} (HxW), expected {h}x{w} "
                f"like {ref_path}",
            )
        out[name] = mask
    return out


def _as_bool_images(value: Tensor | np.ndarray, name: str, shape: torch.Size) -> Tensor:
    t = torch.from_numpy(np.ascontiguousarray(value)) if isinstance(value, np.ndarray) else value
    images = _as_images(t, name)
    if images.shape != shape:
        raise ValueError(
            f"{name}: shape {tuple(t.shape)} does not match the ground truth's {tuple(shape)}"
        )
    return images if images.dtype == torch.bool else images > 0.5


def region_metrics_per_image(
    pred: Tensor,
    gt: Tensor,
    valid: Tensor,
    masks: Mapping[str, Tensor | np.ndarray],
    thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
) -> dict[str, dict[str, Tensor]]:
    """:func:`~mvskit.evaluation.depth_metrics_per_image` over all valid pixels
    (``"all"``) and over the valid pixels of each region; arguments as
    :func:`depth_metrics_by_region`. Concatenate several calls' tensors per region and
    pass them to :func:`summarize_regions` to average over a dataset."""
    if "all" in masks:
        raise ValueError("masks: the region name 'all' is reserved for every valid pixel")
    g = _as_images(gt, "gt")
    base = _as_bool_images(valid, "valid", g.shape)
    regions = {"all": base}
    for name, mask in masks.items():
        regions[name] = base & _as_bool_images(mask, f"masks[{name!r}]", g.shape)
    return {
        name: depth_metrics_per_image(pred, gt, region.reshape(gt.shape), thresholds)
        for name, region in regions.items()
    }


def summarize_regions(per_region: Mapping[str, dict[str, Tensor]]) -> dict[str, dict[str, float]]:
    """Averages :func:`region_metrics_per_image` results over the images in which each
    region has valid pixels, and adds ``pixels``, the region's valid-pixel count."""
    out: dict[str, dict[str, float]] = {}
    for name, per_image in per_region.items():
        summary: dict[str, float] = dict(summarize_depth_metrics(per_image))
        summary["pixels"] = int(per_image["valid"].sum())
        out[name] = summary
    return out


def depth_metrics_by_region(
    pred: Tensor,
    gt: Tensor,
    valid: Tensor,
    masks: Mapping[str, Tensor],
    thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
) -> dict[str, dict[str, float]]:
    """Depth metrics over all valid pixels and over each region.

    Args:
        pred: :math:`(B, H, W)` (or :math:`(H, W)`, :math:`(B, 1, H, W)`) estimated depth.
        gt: ground-truth depth, same shape.
        valid: validity of the ground truth, same shape (bool, or float above 0.5).
        masks: ``{region: mask}``, each the shape of ``gt`` (bool or float above 0.5;
            NumPy arrays are accepted too), e.g. from :func:`read_phenomenon_masks`.
        thresholds: the X of ``tde(X)``, in depth units.

    Returns:
        ``{"all": {...}, region: {...}, ...}`` (``"all"`` first, then ``masks``' order),
        each with the keys of :func:`~mvskit.evaluation.depth_metrics` (``ade``,
        ``tde_<X>``, ``images``) over the valid pixels of the region, and ``pixels``:
        their count over the batch. Metrics are NaN (and ``images`` 0) for a region
        without a valid pixel.
    """
    return summarize_regions(region_metrics_per_image(pred, gt, valid, masks, thresholds))
