"""Images and masks.

:func:`read_image` returns what the official loaders see: PIL decodes the file (the format
comes from the content, so PNG data under a ``.jpg`` name reads correctly) and the result
is RGB ``uint8``. Masks are single-channel images where values above a threshold are valid.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from mvskit.io.errors import DataError, MissingFileError
from mvskit.io.output import atomic_path

#: File name suffixes recognised as images, in the order they are looked for.
IMAGE_SUFFIXES = (".jpg", ".png", ".jpeg", ".JPG", ".PNG", ".JPEG", ".tif", ".tiff", ".bmp")


def _open(path: Path) -> Image.Image:
    if not path.is_file():
        raise MissingFileError(path, "image not found")
    try:
        img = Image.open(path)
        img.load()
    except UnidentifiedImageError:
        raise DataError(path, "not an image file PIL can decode") from None
    except OSError as exc:
        raise DataError(path, f"cannot decode the image ({exc})") from None
    return img


def read_image(path: str | os.PathLike[str]) -> np.ndarray:
    """Reads an image as RGB ``uint8`` :math:`(H, W, 3)`.

    Grey, palette and RGBA images are converted to RGB (alpha is dropped). 16-bit and
    floating-point images are refused rather than silently clipped.

    Raises:
        MissingFileError: no such file.
        DataError: the file cannot be decoded or has an unsupported pixel format.
    """
    path = Path(path)
    img = _open(path)
    if img.mode in ("I", "I;16", "I;16B", "I;16L", "F"):
        raise DataError(path, f"unsupported pixel format {img.mode!r} (expected 8-bit RGB or grey)")
    if img.mode != "RGB":
        img = img.convert("RGB")
    return np.asarray(img, dtype=np.uint8)


def image_size(path: str | os.PathLike[str]) -> tuple[int, int]:
    """``(H, W)`` of an image file, read from its header only."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "image not found")
    try:
        with Image.open(path) as img:
            width, height = img.size
    except (UnidentifiedImageError, OSError):
        raise DataError(path, "not an image file PIL can decode") from None
    return height, width


def read_mask(path: str | os.PathLike[str], threshold: float = 10) -> np.ndarray:
    """Reads a validity mask: ``True`` where the (grey) value exceeds ``threshold``.

    The default threshold is DTU's rule for ``depth_visual_*.png`` (value > 10), which
    also reads 0/255 masks exactly. 1-bit images count as 0/255 (set pixels are valid).
    """
    path = Path(path)
    img = _open(path)
    # 16-bit masks keep their values; everything else, 1-bit included, is read as 8-bit
    # grey (NumPy reads a 1-bit image as booleans, which no threshold above 1 would pass)
    values = np.asarray(img.convert("L") if img.mode not in ("L", "I", "I;16") else img)
    if values.ndim != 2:
        raise DataError(path, f"expected a single-channel mask, got shape {values.shape}")
    return values > threshold


def _format_for(path: Path) -> str:
    fmt = Image.registered_extensions().get(path.suffix.lower())
    if fmt is None:
        raise ValueError(f"{path}: cannot tell the image format from the suffix {path.suffix!r}")
    return fmt


def write_image(path: str | os.PathLike[str], image: np.ndarray, quality: int = 95) -> Path:
    """Writes an ``uint8`` :math:`(H, W, 3)` or :math:`(H, W)` image atomically; the format
    follows the suffix (JPEG quality ``quality``)."""
    path = Path(path)
    arr = np.asarray(image)
    if arr.dtype != np.uint8 or not (arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] == 3)):
        raise ValueError(
            f"write_image({path}): expected uint8 (H, W, 3) or (H, W), got {arr.dtype} {arr.shape}"
        )
    fmt = _format_for(path)
    options = {"quality": quality} if fmt == "JPEG" else {}
    with atomic_path(path) as tmp:
        Image.fromarray(arr).save(tmp, format=fmt, **options)
    return path


def write_mask(path: str | os.PathLike[str], mask: np.ndarray) -> Path:
    """Writes a boolean mask as a 0/255 single-channel PNG, atomically."""
    arr = np.asarray(mask)
    if arr.ndim != 2:
        raise ValueError(f"write_mask({path}): expected an (H, W) mask, got shape {arr.shape}")
    return write_image(path, np.where(arr.astype(bool), 255, 0).astype(np.uint8))


def find_image(folder: Path, stem: str) -> Path:
    """The image ``folder/stem.<suffix>`` for the first suffix of :data:`IMAGE_SUFFIXES`
    that exists; raises :class:`MissingFileError` otherwise, naming the file with the
    suffix the folder's other images have (``.jpg`` when it has none), so that a missing
    PNG among PNGs is reported as the PNG."""
    for suffix in IMAGE_SUFFIXES:
        candidate = folder / f"{stem}{suffix}"
        if candidate.is_file():
            return candidate
    usual = _usual_suffix(folder)
    others = f"the folder's other images are {usual}" if usual else "the folder has no images"
    raise MissingFileError(
        folder / f"{stem}{usual or '.jpg'}",
        f"image not found ({others}; looked for {stem} with suffixes "
        f"{', '.join(IMAGE_SUFFIXES[:3])}, ...)",
    )


def _usual_suffix(folder: Path) -> str | None:
    """The most common image suffix in ``folder`` (``None`` when it has no images)."""
    counts: dict[str, int] = {}
    try:
        with os.scandir(folder) as it:
            for entry in it:
                suffix = os.path.splitext(entry.name)[1]
                if suffix in IMAGE_SUFFIXES:
                    counts[suffix] = counts.get(suffix, 0) + 1
    except OSError:
        return None
    return max(counts, key=lambda s: (counts[s], -IMAGE_SUFFIXES.index(s))) if counts else None
