"""Colour previews of depth and confidence maps, and per-view contact sheets.

- Depth: the 2nd to 98th percentile of the valid depths (a robust range, so a few
  outliers do not wash the map out) is mapped onto a colour map (``turbo``: near is blue,
  far is red); values outside are clamped; invalid pixels are black.
- Confidence: [0, 1] onto ``magma`` (dark is uncertain).
- Error: absolute depth error from 0 to the 98th percentile onto ``inferno``.
- Contact sheet: panels side by side, each with its title above, as one RGB image.

All functions take and return NumPy arrays; images are ``uint8`` :math:`(H, W, 3)`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from PIL import Image, ImageDraw, ImageFont

DEFAULT_PERCENTILES = (2.0, 98.0)


def _colormap(name: str):
    from matplotlib import colormaps  # lazy: matplotlib is needed for previews alone

    try:
        return colormaps[name]
    except KeyError:
        raise ValueError(f"unknown matplotlib colour map {name!r}") from None


def _apply(values: np.ndarray, valid: np.ndarray, cmap: str) -> np.ndarray:
    rgb = _colormap(cmap)(np.clip(values, 0.0, 1.0))[..., :3]
    rgb = (rgb * 255.0 + 0.5).astype(np.uint8)
    rgb[~valid] = 0
    return rgb


def robust_range(
    values: np.ndarray, valid: np.ndarray | None = None, percentiles=DEFAULT_PERCENTILES
) -> tuple[float, float] | None:
    """``(lo, hi)`` percentiles of the finite valid values, or ``None`` if there are none."""
    values = np.asarray(values, dtype=np.float64)
    ok = np.isfinite(values) if valid is None else (np.asarray(valid, bool) & np.isfinite(values))
    if not ok.any():
        return None
    lo, hi = np.percentile(values[ok], percentiles)
    return float(lo), float(hi)


def depth_preview(
    depth: np.ndarray,
    valid: np.ndarray | None = None,
    *,
    value_range: tuple[float, float] | None = None,
    percentiles: tuple[float, float] = DEFAULT_PERCENTILES,
    cmap: str = "turbo",
) -> np.ndarray:
    """Colour image of an :math:`(H, W)` depth map.

    Args:
        valid: pixels to show (default: finite and positive depth).
        value_range: ``(near, far)`` mapped to the ends of the colour map; default the
            robust percentile range of the valid depths.
    """
    depth = np.asarray(depth, dtype=np.float64)
    if depth.ndim != 2:
        raise ValueError(f"depth_preview: expected an (H, W) map, got shape {depth.shape}")
    ok = np.isfinite(depth) & (depth > 0)
    if valid is not None:
        ok &= np.asarray(valid, bool)
    rng = value_range or robust_range(depth, ok, percentiles)
    if rng is None:
        return np.zeros((*depth.shape, 3), np.uint8)
    lo, hi = rng
    scaled = (depth - lo) / (hi - lo) if hi > lo else np.full_like(depth, 0.5)
    return _apply(np.nan_to_num(scaled), ok, cmap)


def confidence_preview(confidence: np.ndarray, *, cmap: str = "magma") -> np.ndarray:
    """Colour image of an :math:`(H, W)` confidence map in [0, 1]."""
    conf = np.asarray(confidence, dtype=np.float64)
    if conf.ndim != 2:
        raise ValueError(f"confidence_preview: expected an (H, W) map, got shape {conf.shape}")
    ok = np.isfinite(conf)
    return _apply(np.nan_to_num(conf), ok, cmap)


def error_preview(
    error: np.ndarray, valid: np.ndarray, *, upper: float | None = None, cmap: str = "inferno"
) -> np.ndarray:
    """Colour image of an absolute error map, 0 to ``upper`` (default: 98th percentile)."""
    error = np.asarray(error, dtype=np.float64)
    ok = np.asarray(valid, bool) & np.isfinite(error)
    if upper is None:
        rng = robust_range(error, ok, (0.0, 98.0))
        upper = rng[1] if rng is not None else 1.0
    upper = upper if upper > 0 else 1.0
    return _apply(np.nan_to_num(error / upper), ok, cmap)


def contact_sheet(
    panels: Sequence[tuple[str, np.ndarray]], *, gap: int = 4, title_height: int = 16
) -> np.ndarray:
    """Panels side by side (resized to the first panel's height), titled above."""
    if not panels:
        raise ValueError("contact_sheet: no panels")
    height = panels[0][1].shape[0]
    images = []
    for title, arr in panels:
        arr = np.asarray(arr)
        if arr.dtype != np.uint8:
            raise ValueError(f"contact_sheet: panel {title!r} is {arr.dtype}, expected uint8")
        img = Image.fromarray(arr).convert("RGB")
        if img.height != height:
            width = max(1, round(img.width * height / img.height))
            img = img.resize((width, height), Image.Resampling.NEAREST)
        images.append((title, img))
    width = sum(img.width for _, img in images) + gap * (len(images) - 1)
    sheet = Image.new("RGB", (width, height + title_height), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    font = ImageFont.load_default()
    x = 0
    for title, img in images:
        sheet.paste(img, (x, title_height))
        draw.text((x + 2, 2), title, fill=(0, 0, 0), font=font)
        x += img.width + gap
    return np.asarray(sheet)


def to_uint8_image(image: np.ndarray) -> np.ndarray:
    """:math:`(3, H, W)` floats in [0, 1] (a network input image) -> ``uint8``
    :math:`(H, W, 3)`."""
    arr = np.asarray(image, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[0] != 3:
        raise ValueError(f"to_uint8_image: expected a (3, H, W) image, got shape {arr.shape}")
    return (np.clip(arr.transpose(1, 2, 0), 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
