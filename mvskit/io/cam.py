"""MVSNet camera files (``cams/%08d_cam.txt``).

Layout (line numbers 1-based)::

    1      extrinsic
    2-5    4x4 cam_from_world (world-to-camera), row-major, last row 0 0 0 1
    6      (blank)
    7      intrinsic
    8-10   3x3 K in pixels of the image the file belongs to
    11     (blank)
    12     DEPTH_MIN DEPTH_INTERVAL [NUM_DEPTH [DEPTH_MAX]]

Matrices are parsed as float32, as every official reader does (each number goes through
float64 first, then float32). Depth is z-depth in the dataset unit. Lines after the depth
line are ignored. Some datasets (Tanks and Temples, BlendedMVS) store ``DEPTH_MIN ...
DEPTH_MAX`` with the maximum last; :attr:`Camera.depth_line` keeps every number so the
dataset adapters apply their own rule.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mvskit.io.checks import (
    depth_range_problem,
    extrinsic_problem,
    finite_problem,
    intrinsic_problem,
)
from mvskit.io.errors import DataError, MissingFileError
from mvskit.io.output import atomic_write_text


@dataclass(eq=False)
class Camera:
    """The content of one MVSNet camera file.

    Attributes:
        K: :math:`(3, 3)` float32 intrinsics in pixels.
        cam_from_world: :math:`(4, 4)` float32 world-to-camera transform (OpenCV axes).
        depth_min: first value of the depth line (``None`` when the file has none).
        depth_interval: second value of the depth line.
        num_depth: third value, when present.
        depth_max: fourth value, when present.
        depth_line: every number of the depth line, in order.
        path: the file it was read from, if any.
        depth_line_no: 1-based line number of the depth line in ``path`` (0 if none).
    """

    K: np.ndarray
    cam_from_world: np.ndarray
    depth_min: float | None = None
    depth_interval: float | None = None
    num_depth: float | None = None
    depth_max: float | None = None
    depth_line: tuple[float, ...] = ()
    path: Path | None = field(default=None, compare=False)
    depth_line_no: int = field(default=0, compare=False)

    @property
    def center(self) -> np.ndarray:
        """Camera centre in world coordinates, float64 :math:`(3,)`."""
        R = self.cam_from_world[:3, :3].astype(np.float64)
        t = self.cam_from_world[:3, 3].astype(np.float64)
        return -R.T @ t


def _numbers(text: str, count: int, path: Path, line: int, what: str) -> list[float]:
    tokens = text.split()
    try:
        values = [float(tok) for tok in tokens]
    except ValueError:
        raise DataError(
            path, f"{what}: expected {count} numbers, got {text.strip()!r}", line
        ) from None
    if len(values) != count:
        raise DataError(
            path, f"{what}: expected {count} numbers, got {len(values)} ({text.strip()!r})", line
        )
    return values


def _header(lines: list[str], index: int, word: str, path: Path) -> None:
    if index >= len(lines):
        raise DataError(path, f"truncated camera file: expected {word!r} here", index + 1)
    if lines[index].strip().lower() != word:
        raise DataError(
            path, f"expected the header {word!r}, got {lines[index].strip()!r}", index + 1
        )


def _matrix(lines: list[str], start: int, n: int, path: Path, what: str) -> np.ndarray:
    rows = []
    for r in range(n):
        i = start + r
        if i >= len(lines):
            raise DataError(path, f"truncated camera file: {what} row {r + 1} is missing", i + 1)
        try:
            rows.append(_numbers(lines[i], n, path, i + 1, f"{what} row {r + 1}"))
        except DataError as err:
            if i == len(lines) - 1:  # the file ends inside the matrix
                raise DataError(path, f"truncated camera file: {err.reason}", i + 1) from None
            raise
    # float64 text -> float32, as np.fromstring(..., dtype=np.float32) does
    return np.asarray(rows, dtype=np.float64).astype(np.float32)


def parse_cam(
    text: str, path: str | os.PathLike[str] = "<cam>", *, check_depth: bool = True
) -> Camera:
    """Parses the text of a camera file; see :func:`read_cam`."""
    path = Path(path)
    lines = text.splitlines()
    # Skip leading blank lines; then the layout is fixed, as the official readers assume.
    first = next((i for i, s in enumerate(lines) if s.strip()), len(lines))
    if first == len(lines):
        raise DataError(path, "empty camera file (expected 'extrinsic', a 4x4 matrix, ...)")
    _header(lines, first, "extrinsic", path)
    E = _matrix(lines, first + 1, 4, path, "extrinsic")
    i = first + 5
    while i < len(lines) and not lines[i].strip():
        i += 1
    _header(lines, i, "intrinsic", path)
    K = _matrix(lines, i + 1, 3, path, "intrinsic")
    j = i + 4
    while j < len(lines) and not lines[j].strip():
        j += 1
    for what, values, line in (("extrinsic", E, first + 2), ("intrinsic", K, i + 2)):
        problem = finite_problem(values, f"the {what} matrix")
        if problem:
            raise DataError(path, problem, line)
    problem = extrinsic_problem(E)
    if problem:
        raise DataError(path, problem, first + 2)
    problem = intrinsic_problem(K)
    if problem:
        raise DataError(path, problem, i + 2)

    cam = Camera(K=K, cam_from_world=E, path=path)
    if j >= len(lines):
        if check_depth:
            raise DataError(
                path,
                "truncated camera file: the depth line 'DEPTH_MIN DEPTH_INTERVAL "
                "[NUM_DEPTH [DEPTH_MAX]]' is missing",
                j + 1,
            )
        return cam
    tokens = lines[j].split()
    try:
        depth = tuple(float(t) for t in tokens)
    except ValueError:
        raise DataError(
            path,
            f"depth line: expected 2 to 4 numbers 'DEPTH_MIN DEPTH_INTERVAL [NUM_DEPTH "
            f"[DEPTH_MAX]]', got {lines[j].strip()!r}",
            j + 1,
        ) from None
    if check_depth and not 2 <= len(depth) <= 4:
        raise DataError(
            path,
            f"depth line: expected 2 to 4 numbers 'DEPTH_MIN DEPTH_INTERVAL [NUM_DEPTH "
            f"[DEPTH_MAX]]', got {len(depth)}",
            j + 1,
        )
    cam.depth_line = depth
    cam.depth_line_no = j + 1
    padded = [*depth, None, None, None, None]
    cam.depth_min, cam.depth_interval, cam.num_depth, cam.depth_max = padded[:4]
    if check_depth:
        problem = finite_problem(np.asarray(depth), "the depth line") or depth_range_problem(
            depth[0], cam.depth_max, depth[1]
        )
        if problem is None and cam.num_depth is not None and cam.num_depth < 1:
            problem = f"NUM_DEPTH is {cam.num_depth:g}; expected at least 1"
        if problem:
            raise DataError(path, problem, j + 1)
    return cam


def read_cam(path: str | os.PathLike[str], *, check_depth: bool = True) -> Camera:
    """Reads and checks an MVSNet camera file.

    Args:
        path: the ``*_cam.txt`` file.
        check_depth: require a valid depth line (positive, increasing). Pass ``False`` for
            files whose depth line is absent or zero, such as the cameras official test
            scripts write next to their depth maps.

    Raises:
        MissingFileError: the file does not exist.
        DataError: malformed or truncated file, non-finite values, a matrix that is not a
            rotation, singular intrinsics, or a zero, negative or inverted depth range; the
            message names the file and line.
    """
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "camera file not found")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise DataError(path, "not a text camera file (cannot decode it as UTF-8)") from None
    return parse_cam(text, path, check_depth=check_depth)


def _row(values: np.ndarray) -> str:
    """Shortest text that reads back to the same value in the array's precision."""
    if values.dtype == np.float32:
        return " ".join(str(v) for v in values)
    return " ".join(repr(float(v)) for v in values)


def format_cam(
    K: np.ndarray,
    cam_from_world: np.ndarray,
    depth_min: float | None = None,
    depth_interval: float | None = None,
    num_depth: float | None = None,
    depth_max: float | None = None,
) -> str:
    """The text of a camera file (numbers written so that float64 values read back
    exactly). The depth line holds the values that are given, in order."""
    K, E = np.asarray(K), np.asarray(cam_from_world)
    K = K if K.dtype == np.float32 else K.astype(np.float64)
    E = E if E.dtype == np.float32 else E.astype(np.float64)
    if K.shape != (3, 3) or E.shape != (4, 4):
        raise ValueError(
            f"format_cam: expected K (3, 3) and cam_from_world (4, 4), got {K.shape} and {E.shape}"
        )
    depth: list[float] = []
    for value in (depth_min, depth_interval, num_depth, depth_max):
        if value is None:
            break
        depth.append(float(value))
    out = ["extrinsic", *(_row(r) for r in E), "", "intrinsic", *(_row(r) for r in K), ""]
    if depth:
        if depth_max is not None and num_depth is None:
            raise ValueError("format_cam: depth_max needs num_depth (the line is positional)")
        num = f"{int(depth[2])}" if len(depth) > 2 and float(depth[2]).is_integer() else None
        parts = [repr(v) for v in depth]
        if num is not None:
            parts[2] = num
        out.append(" ".join(parts))
    return "\n".join(out) + "\n"


def write_cam(
    path: str | os.PathLike[str],
    K: np.ndarray | Camera,
    cam_from_world: np.ndarray | None = None,
    depth_min: float | None = None,
    depth_interval: float | None = None,
    num_depth: float | None = None,
    depth_max: float | None = None,
) -> Path:
    """Writes a camera file atomically (temporary file, then rename).

    Call it either with a :class:`Camera` (``write_cam(path, cam)``) or with the values
    (``write_cam(path, K, cam_from_world, depth_min, depth_interval[, num_depth[,
    depth_max]])``). Values are checked like :func:`read_cam` checks them, so a file this
    writes always reads back.
    """
    if isinstance(K, Camera):
        cam = K
        text = format_cam(
            cam.K,
            cam.cam_from_world,
            cam.depth_min,
            cam.depth_interval,
            cam.num_depth,
            cam.depth_max,
        )
        depth_min = cam.depth_min
    else:
        if cam_from_world is None:
            raise TypeError("write_cam: cam_from_world is required when K is a matrix")
        text = format_cam(K, cam_from_world, depth_min, depth_interval, num_depth, depth_max)
    path = Path(path)
    parse_cam(text, path, check_depth=depth_min is not None)
    atomic_write_text(path, text)
    return path
