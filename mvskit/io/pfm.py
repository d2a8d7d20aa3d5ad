"""PFM depth and confidence maps.

Header: ``Pf`` (one channel) or ``PF`` (three), then ``W H``, then the scale, whose sign
gives the byte order (negative: little-endian). Raw float32 rows follow, **bottom row
first**; :func:`read_pfm` returns top row first and :func:`write_pfm` flips back, as the
official readers and writers do.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from mvskit.io.errors import DataError, MissingFileError
from mvskit.io.output import atomic_write_bytes


def _next_line(data: bytes, start: int, path: Path, line: int) -> tuple[str, int]:
    end = data.find(b"\n", start)
    if end < 0 or end - start > 64:
        raise DataError(path, "truncated or malformed PFM header", line)
    try:
        return data[start:end].decode("ascii").strip(), end + 1
    except UnicodeDecodeError:
        raise DataError(path, "malformed PFM header (not ASCII)", line) from None


def _kind_and_size(data: bytes, path: Path) -> tuple[int, int, int, int]:
    """``(channels, width, height, offset of line 3)`` from the first two header lines."""
    kind, pos = _next_line(data, 0, path, 1)
    if kind not in ("Pf", "PF"):
        raise DataError(path, f"not a PFM file: first line is {kind!r}, expected 'Pf' or 'PF'", 1)
    dims, pos = _next_line(data, pos, path, 2)
    try:
        width, height = (int(v) for v in dims.split())
    except ValueError:
        raise DataError(path, f"expected 'WIDTH HEIGHT', got {dims!r}", 2) from None
    if width <= 0 or height <= 0:
        raise DataError(
            path,
            f"image size {height}x{width} (HxW; the header says WIDTH HEIGHT) must be positive",
            2,
        )
    return (3 if kind == "PF" else 1), width, height, pos


def decode_pfm(data: bytes, path: str | os.PathLike[str] = "<pfm>") -> np.ndarray:
    """Decodes PFM bytes; see :func:`read_pfm`."""
    path = Path(path)
    channels, width, height, pos = _kind_and_size(data, path)
    scale_text, pos = _next_line(data, pos, path, 3)
    try:
        scale = float(scale_text)
    except ValueError:
        raise DataError(path, f"expected the scale (a number), got {scale_text!r}", 3) from None
    if scale == 0 or not np.isfinite(scale):
        raise DataError(path, f"the scale is {scale_text!r}; expected a non-zero number", 3)
    count = width * height * channels
    payload = len(data) - pos
    if payload < 4 * count:
        raise DataError(
            path,
            f"truncated PFM data: {height}x{width}x{channels} (HxWxC) float32 needs "
            f"{4 * count} bytes, "
            f"the file has {payload}",
        )
    dtype = np.dtype("<f4") if scale < 0 else np.dtype(">f4")
    values = np.frombuffer(data, dtype=dtype, count=count, offset=pos)
    shape = (height, width, 3) if channels == 3 else (height, width)
    return np.ascontiguousarray(np.flipud(values.reshape(shape)), dtype=np.float32)


def read_pfm(path: str | os.PathLike[str]) -> np.ndarray:
    """Reads a PFM file as float32 :math:`(H, W)` (``Pf``) or :math:`(H, W, 3)` (``PF``),
    top row first.

    Raises:
        MissingFileError: no such file.
        DataError: bad header or truncated data (the message names the file).
    """
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "PFM file not found")
    return decode_pfm(path.read_bytes(), path)


def pfm_size(path: str | os.PathLike[str]) -> tuple[int, int]:
    """``(H, W)`` from a PFM header without reading the data."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "PFM file not found")
    with path.open("rb") as f:
        head = f.read(256)
    _, width, height, _ = _kind_and_size(head, path)
    return height, width


def encode_pfm(array: np.ndarray) -> bytes:
    """PFM bytes (little-endian float32, scale -1) of :math:`(H, W)` or :math:`(H, W, 3)`."""
    arr = np.asarray(array)
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    if not (arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] == 3)):
        raise ValueError(f"write_pfm: expected an (H, W) or (H, W, 3) array, got {arr.shape}")
    if arr.dtype.kind not in "fiub":
        raise ValueError(f"write_pfm: expected a real-valued array, got dtype {arr.dtype}")
    kind = b"PF" if arr.ndim == 3 else b"Pf"
    header = kind + b"\n%d %d\n-1.000000\n" % (arr.shape[1], arr.shape[0])
    return header + np.ascontiguousarray(np.flipud(arr), dtype="<f4").tobytes()


def write_pfm(path: str | os.PathLike[str], array: np.ndarray) -> Path:
    """Writes a PFM file atomically (values are stored as float32)."""
    path = Path(path)
    atomic_write_bytes(path, encode_pfm(array))
    return path
