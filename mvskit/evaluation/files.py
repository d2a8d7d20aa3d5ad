"""Evaluating files: depth maps against ground-truth maps, clouds against DTU or Tanks and
Temples ground truth, with results as plain dictionaries (JSON-ready).

Convention: files are matched by the last integer in their name (``00000012.pfm``,
``depth_map_0012.pfm`` and ``depth_visual_0012.png`` are all view 12; ``mvsnet001.ply``
and ``scan1.ply`` are both scan 1).
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mvskit.evaluation.depth import (
    DEFAULT_THRESHOLDS,
    depth_metrics_per_image,
    summarize_depth_metrics,
)
from mvskit.evaluation.dtu import ObsMask, dtu_eval, load_plane, visualize
from mvskit.evaluation.phenomena import (
    phenomenon_mask_path,
    read_phenomenon_masks,
    region_metrics_per_image,
    scan_phenomena,
    summarize_regions,
)
from mvskit.io import DataError, MissingFileError, read_mask, read_pfm
from mvskit.io.ply import read_ply

_NUMBER = re.compile(r"(\d+)(?!.*\d)")

#: mask files, preferred in this order where several match a view
MASK_SUFFIXES = (".png", ".jpg", ".pfm")


def jsonable(value: Any) -> Any:
    """``value`` with NaN and infinite floats replaced by None (strict JSON has neither),
    NumPy scalars and arrays as Python numbers and lists, and paths as strings."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    return value


def file_number(path: str | os.PathLike[str]) -> int | None:
    """The last integer in a file's stem, or None."""
    m = _NUMBER.search(Path(path).stem)
    return int(m.group(1)) if m else None


def _indexed(folder: Path, suffixes: tuple[str, ...]) -> dict[int, Path]:
    """The files of ``folder`` by view number. Where files of several suffixes match a
    view, the suffix listed first wins (DTU's ``Depths_raw/<scan>`` holds the mask
    ``depth_visual_0012.png`` next to the depth ``depth_map_0012.pfm``); two files of the
    same suffix are an error."""
    out: dict[int, Path] = {}
    rank = {s: i for i, s in enumerate(suffixes)}
    for p in sorted(folder.iterdir()):
        n = file_number(p)
        suffix = p.suffix.lower()
        if not p.is_file() or suffix not in rank or n is None:
            continue
        known = out.get(n)
        if known is not None:
            mine, theirs = rank[suffix], rank[known.suffix.lower()]
            if mine == theirs:
                raise DataError(p, f"view {n} matches two files: {known.name} and {p.name}")
            if mine > theirs:
                continue
        out[n] = p
    return out


def depth_pairs(
    pred: str | os.PathLike[str],
    gt: str | os.PathLike[str],
    mask: str | os.PathLike[str] | None,
    *,
    partial: bool = False,
) -> list[tuple[int, Path, Path, Path | None]]:
    """``(view, pred, gt, mask)`` for single files or folders matched by view number.

    Every ground-truth view of a folder needs its prediction (a missing one is an error
    naming the views), unless ``partial``: then only the views both folders have count."""
    pred, gt = Path(pred), Path(gt)
    if pred.is_file():
        if not gt.is_file():
            raise MissingFileError(gt, "ground-truth depth file not found")
        view = file_number(pred) or 0
        m = Path(mask) if mask is not None else None
        if m is not None and m.is_dir():
            found = _indexed(m, MASK_SUFFIXES).get(view)
            if found is None:
                raise MissingFileError(m, f"no mask for view {view}")
            m = found
        return [(view, pred, gt, m)]
    for folder, what in ((pred, "predictions"), (gt, "ground truth")):
        if not folder.is_dir():
            raise MissingFileError(folder, f"{what}: no such file or folder")
    preds, gts = _indexed(pred, (".pfm",)), _indexed(gt, (".pfm",))
    masks = _indexed(Path(mask), MASK_SUFFIXES) if mask is not None else {}
    common = sorted(set(preds) & set(gts))
    if not common:
        raise DataError(pred, f"no view number is shared by the .pfm files here and in {gt}")
    missing = sorted(set(gts) - set(preds))
    if missing and not partial:
        raise MissingFileError(
            pred,
            f"no prediction for {len(missing)} of the {len(gts)} ground-truth views "
            f"(views {missing[:10]}); pass --partial to score only the {len(common)} views "
            f"both folders have",
        )
    if mask is not None:
        lacking = [v for v in common if v not in masks]
        if lacking:
            raise MissingFileError(Path(mask), f"no mask for views {lacking[:10]}")
    return [(v, preds[v], gts[v], masks.get(v)) for v in common]


def _read_mask(path: Path, shape: tuple[int, ...]) -> np.ndarray:
    m = read_pfm(path) > 0.5 if path.suffix.lower() == ".pfm" else read_mask(path)
    if m.shape != shape:
        raise DataError(
            path, f"mask is {m.shape[1]}x{m.shape[0]}, the depth maps {shape[1]}x{shape[0]}"
        )
    return m


def find_region_scan(gt: str | os.PathLike[str]) -> Path | None:
    """The scan folder holding phenomenon masks (``masks/<phenomenon>/``) for the ground
    truth ``gt`` (a depth file or folder): the folder itself (DTU ``Depths_raw/<scan>``)
    or the one above it (MVSNet ``<scan>/depths``); None when neither has any."""
    folder = Path(gt)
    if folder.is_file():
        folder = folder.parent
    for candidate in (folder, folder.parent):
        if scan_phenomena(candidate):
            return candidate
    return None


def evaluate_depth_files(
    pairs: Sequence[tuple[int, Path, Path, Path | None]],
    thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
    regions: str | os.PathLike[str] | None = None,
) -> dict[str, Any]:
    """Metrics of each pair and their mean over images (see
    :func:`~mvskit.evaluation.depth_metrics`). Without a mask, ground truth > 0 is valid.

    With ``regions``, a scan folder with phenomenon masks (see
    :func:`~mvskit.evaluation.read_phenomenon_masks`), the result also holds
    ``"regions"``: the metrics over all valid pixels and over each phenomenon's region
    (:func:`~mvskit.evaluation.depth_metrics_by_region`, averaged over the images in which
    the region has valid pixels), and each image's row its own ``"regions"``."""
    rows = []
    parts = []
    region_parts: dict[str, list[dict[str, torch.Tensor]]] = {}
    region_dir = Path(regions) if regions is not None else None
    for view, p, g, m in pairs:
        pred, gt = read_pfm(p), read_pfm(g)
        if pred.shape != gt.shape:
            raise DataError(
                p,
                f"depth map is {pred.shape[1]}x{pred.shape[0]} but its ground truth {g} is "
                f"{gt.shape[1]}x{gt.shape[0]} (evaluate at the ground truth's resolution)",
            )
        valid = _read_mask(m, gt.shape) if m is not None else gt > 0
        tensors = (
            torch.from_numpy(pred.copy()),
            torch.from_numpy(gt.copy()),
            torch.from_numpy(valid.copy()),
        )
        per = depth_metrics_per_image(*tensors, thresholds)
        parts.append(per)
        row: dict[str, Any] = {
            "view": view,
            "pred": str(p),
            **{k: float(v[0]) for k, v in per.items()},
        }
        if region_dir is not None:
            masks = read_phenomenon_masks(region_dir, view)
            for name, mask in masks.items():
                if mask.shape != gt.shape:
                    raise DataError(
                        phenomenon_mask_path(region_dir, name, view),
                        f"mask is {mask.shape[1]}x{mask.shape[0]}, the ground truth {g} "
                        f"{gt.shape[1]}x{gt.shape[0]}",
                    )
            per_region = region_metrics_per_image(*tensors, masks, thresholds)
            for name, values in per_region.items():
                region_parts.setdefault(name, []).append(values)
            row["regions"] = {
                name: {k: float(v[0]) for k, v in values.items()}
                for name, values in per_region.items()
            }
        rows.append(row)
    merged = {k: torch.cat([q[k] for q in parts]) for k in parts[0]}
    result: dict[str, Any] = {"mean": summarize_depth_metrics(merged), "images": rows}
    if region_dir is not None:
        result["regions_from"] = str(region_dir)
        result["regions"] = summarize_regions(
            {
                name: {k: torch.cat([q[k] for q in values]) for k in values[0]}
                for name, values in region_parts.items()
            }
        )
    return result


def evaluate_dtu_file(
    pred_path: str | os.PathLike[str],
    gt_path: str | os.PathLike[str],
    obs_mask_path: str | os.PathLike[str] | None = None,
    plane_path: str | os.PathLike[str] | None = None,
    vis_dir: str | os.PathLike[str] | None = None,
    name: str | None = None,
    **options: Any,
) -> dict[str, Any]:
    """:func:`~mvskit.evaluation.dtu.dtu_eval` on files; ``options`` go to it."""
    pred = read_ply(pred_path).xyz
    gt = read_ply(gt_path).xyz
    if len(pred) == 0:
        raise DataError(pred_path, "the predicted cloud has no points")
    obs = ObsMask.load(obs_mask_path) if obs_mask_path is not None else None
    plane = load_plane(plane_path) if plane_path is not None else None
    result = dtu_eval(
        pred, gt, obs_mask=obs, plane=plane, keep_distances=vis_dir is not None, **options
    )
    if vis_dir is not None:
        max_dist = options.get("max_dist", 20.0)
        visualize(result, pred, gt, vis_dir, name or Path(pred_path).stem, max_dist=max_dist)
    return {
        "pred": str(pred_path),
        "gt": str(gt_path),
        "obs_mask": None if obs_mask_path is None else str(obs_mask_path),
        "plane": None if plane_path is None else str(plane_path),
        **result.to_dict(),
    }
