"""PLY point clouds: coloured vertices, written atomically and streamable.

Written files are ``binary_little_endian 1.0`` with vertex properties ``x y z`` (float32)
and, when colours are given, ``red green blue`` (uchar) — the layout the official MVS
fusion scripts write with ``plyfile`` and that open3d, MeshLab and the benchmark tools
read. :class:`PlyWriter` appends chunks to a temporary body and writes the header (which
holds the vertex count) only when it is closed, so memory stays bounded however many
points are written; the finished file replaces the target in one rename.

Reading goes through ``plyfile`` (ASCII and both binary byte orders, any numeric property
type); only the vertex element is read, faces are ignored.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

import numpy as np
from plyfile import PlyData, PlyParseError

from mvskit.io.errors import DataError, MissingFileError
from mvskit.io.output import atomic_path, temp_file

#: The header comment of every PLY file mvskit writes (``--overwrite`` replaces only those).
MVSKIT_COMMENT = "comment written by mvskit"

_XYZ = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
_RGB = [("red", "u1"), ("green", "u1"), ("blue", "u1")]


@dataclass
class PlyPoints:
    """Vertices of a PLY file: ``xyz`` float64 :math:`(N, 3)`, ``rgb`` uint8 :math:`(N, 3)`
    or ``None`` when the file has no colours."""

    xyz: np.ndarray
    rgb: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.xyz.shape[0])


def _as_arrays(xyz: object, rgb: object | None) -> tuple[np.ndarray, np.ndarray | None]:
    to_np = lambda a: a.detach().cpu().numpy() if hasattr(a, "detach") else np.asarray(a)  # noqa: E731
    p = to_np(xyz)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points: expected shape (N, 3), got {p.shape}")
    c = None
    if rgb is not None:
        c = to_np(rgb)
        if c.shape != p.shape:
            raise ValueError(f"colours: expected shape {p.shape} like the points, got {c.shape}")
        if c.dtype != np.uint8:
            if c.size and (c.min() < 0 or c.max() > 255):
                raise ValueError("colours: expected values in 0..255 (uint8)")
            if c.dtype.kind == "f" and not np.array_equal(c, np.round(c)):
                raise ValueError(
                    "colours: expected integers 0..255 (uint8), got fractional values "
                    "(colours in [0, 1] need scaling by 255)"
                )
            c = c.astype(np.uint8)
    return p, c


def _header(count: int, colours: bool) -> bytes:
    lines = ["ply", "format binary_little_endian 1.0", MVSKIT_COMMENT, f"element vertex {count}"]
    lines += [f"property float {n}" for n in "xyz"]
    if colours:
        lines += [f"property uchar {n}" for n in ("red", "green", "blue")]
    lines.append("end_header")
    return ("\n".join(lines) + "\n").encode("ascii")


def _records(xyz: np.ndarray, rgb: np.ndarray | None) -> np.ndarray:
    rec = np.empty(len(xyz), dtype=_XYZ + (_RGB if rgb is not None else []))
    rec["x"], rec["y"], rec["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    if rgb is not None:
        rec["red"], rec["green"], rec["blue"] = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    return rec


class PlyWriter:
    """Streams coloured points into a PLY file.

    >>> with PlyWriter("cloud.ply") as ply:  # doctest: +SKIP
    ...     for xyz, rgb in chunks:
    ...         ply.add(xyz, rgb)

    Args:
        path: the target; it appears (or is replaced) only when the writer closes
            without an error.
        colours: whether the vertices carry ``red green blue``.
    """

    def __init__(self, path: str | os.PathLike[str], colours: bool = True) -> None:
        self.path = Path(path)
        self.colours = colours
        self.count = 0
        self._body_path = temp_file(self.path, suffix=".body")
        self._body = open(self._body_path, "wb")  # noqa: SIM115 (closed by close/abort)
        self._closed = False

    def add(self, xyz: object, rgb: object | None = None) -> None:
        """Appends points :math:`(N, 3)` (and colours :math:`(N, 3)` uint8)."""
        p, c = _as_arrays(xyz, rgb)
        if self.colours and c is None:
            raise ValueError(f"{self.path}: this writer stores colours; give rgb with the points")
        self._body.write(_records(p, c if self.colours else None).tobytes())
        self.count += len(p)

    def close(self) -> Path:
        """Writes the file (header, then the body) atomically."""
        if self._closed:
            return self.path
        self._body.close()
        try:
            with atomic_path(self.path) as tmp, open(tmp, "wb") as out:
                out.write(_header(self.count, self.colours))
                with open(self._body_path, "rb") as body:
                    shutil.copyfileobj(body, out, 1 << 22)
        finally:
            self._body_path.unlink(missing_ok=True)
            self._closed = True
        return self.path

    def abort(self) -> None:
        """Discards everything written; the target is left as it was."""
        if not self._closed:
            self._body.close()
            self._body_path.unlink(missing_ok=True)
            self._closed = True

    def __enter__(self) -> PlyWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def write_ply(path: str | os.PathLike[str], xyz: object, rgb: object | None = None) -> Path:
    """Writes points (and colours) as a binary PLY, atomically."""
    p, c = _as_arrays(xyz, rgb)
    with atomic_path(path) as tmp, open(tmp, "wb") as out:
        out.write(_header(len(p), c is not None))
        out.write(_records(p, c).tobytes())
    return Path(path)


def written_by_mvskit(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a PLY file whose header carries :data:`MVSKIT_COMMENT`."""
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
    except OSError:
        return False
    header = head.split(b"end_header", 1)[0]
    return head.startswith(b"ply") and MVSKIT_COMMENT.encode() in header.splitlines()


def read_ply(path: str | os.PathLike[str]) -> PlyPoints:
    """Reads the vertices of a PLY file (points, and colours when present).

    Raises:
        MissingFileError: no such file.
        DataError: not a PLY file, or no vertex element with ``x y z``.
    """
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "point cloud not found")
    try:
        data = PlyData.read(str(path))
    except (PlyParseError, ValueError, EOFError) as exc:
        raise DataError(path, f"not a readable PLY file ({exc})") from None
    try:
        vertex = data["vertex"]
    except KeyError:
        raise DataError(path, "no 'vertex' element") from None
    names = {p.name for p in vertex.properties}
    missing = [n for n in "xyz" if n not in names]
    if missing:
        raise DataError(path, f"vertices lack the properties {missing} (expected x, y, z)")
    v = vertex.data
    xyz = np.stack([np.asarray(v[n], dtype=np.float64) for n in "xyz"], axis=1)
    rgb = None
    for keys in (
        ("red", "green", "blue"),
        ("r", "g", "b"),
        ("diffuse_red", "diffuse_green", "diffuse_blue"),
    ):
        if all(k in names for k in keys):
            rgb = np.stack([np.asarray(v[k]) for k in keys], axis=1)
            if rgb.dtype != np.uint8:
                rgb = np.clip(np.rint(rgb * (255 if rgb.dtype.kind == "f" else 1)), 0, 255).astype(
                    np.uint8
                )
            break
    return PlyPoints(xyz, rgb)
