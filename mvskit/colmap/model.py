"""COLMAP sparse models (``cameras``, ``images``, ``points3D``), text and binary.

Conventions of the format (COLMAP's, kept as stored here): quaternions are
``(qw, qx, qy, qz)`` of the world-to-camera rotation, ``tvec`` its translation, so
``x_cam = R(q) x_world + t``; pixel coordinates put the centre of the top-left pixel at
``(0.5, 0.5)``, half a pixel off mvskit's convention (the conversion to MVSNet cameras
subtracts it). Binary files are little-endian.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mvskit.io.errors import DataError, MissingFileError
from mvskit.utils.atomic import atomic_path

# id, name and number of parameters of each camera model, as COLMAP numbers them
_CAMERA_MODEL_TABLE = """
0  SIMPLE_PINHOLE              3
1  PINHOLE                     4
2  SIMPLE_RADIAL               4
3  RADIAL                      5
4  OPENCV                      8
5  OPENCV_FISHEYE              8
6  FULL_OPENCV                 12
7  FOV                         5
8  SIMPLE_RADIAL_FISHEYE       4
9  RADIAL_FISHEYE              5
10 THIN_PRISM_FISHEYE          12
11 RAD_TAN_THIN_PRISM_FISHEYE  16
"""
#: model id -> (name, number of parameters)
CAMERA_MODELS: dict[int, tuple[str, int]] = {
    int(mid): (name, int(n))
    for mid, name, n in (row.split() for row in _CAMERA_MODEL_TABLE.strip().splitlines())
}
MODEL_IDS = {name: (mid, n) for mid, (name, n) in CAMERA_MODELS.items()}


@dataclass
class ColmapCamera:
    id: int
    model: str
    width: int
    height: int
    params: np.ndarray


@dataclass
class ColmapImage:
    id: int
    qvec: np.ndarray  # (qw, qx, qy, qz)
    tvec: np.ndarray
    camera_id: int
    name: str
    xys: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    point3D_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    @property
    def cam_from_world(self) -> np.ndarray:
        """4x4 float64 world-to-camera transform."""
        E = np.eye(4)
        E[:3, :3] = qvec_to_rotmat(self.qvec)
        E[:3, 3] = self.tvec
        return E


@dataclass
class ColmapPoint:
    id: int
    xyz: np.ndarray
    rgb: np.ndarray
    error: float
    image_ids: np.ndarray
    point2D_idxs: np.ndarray


@dataclass
class ColmapModel:
    cameras: dict[int, ColmapCamera]
    images: dict[int, ColmapImage]
    points: dict[int, ColmapPoint]
    path: Path | None = None
    ext: str = ".txt"


def qvec_to_rotmat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion ``(w, x, y, z)`` (normalised first)."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotmat_to_qvec(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` with ``w >= 0`` of a rotation matrix (Shepperd's
    method: divide by the largest of the four diagonal combinations)."""
    R = np.asarray(R, dtype=np.float64)
    t = np.trace(R)
    cands = [t, R[0, 0], R[1, 1], R[2, 2]]
    k = int(np.argmax(cands))
    if k == 0:
        s = 2.0 * np.sqrt(1.0 + t)
        q = [s / 4, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif k == 1:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, s / 4, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif k == 2:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, s / 4, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, s / 4]
    qv = np.array(q)
    qv /= np.linalg.norm(qv)
    return qv if qv[0] >= 0 else -qv


# --- text ------------------------------------------------------------------------------
def _content_lines(path: Path) -> list[tuple[int, str]]:
    if not path.is_file():
        raise MissingFileError(path, "COLMAP model file not found")
    return [(n, s) for n, s in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)]


def _skipped(text: str) -> bool:
    """A blank line or a ``#`` comment."""
    return not text.strip() or text.lstrip().startswith("#")


def _records(path: Path) -> Iterator[tuple[int, list[str]]]:
    """Line number and fields of every line that is neither blank nor a comment."""
    for n, text in _content_lines(path):
        if not _skipped(text):
            yield n, text.split()


def _parse(tokens: list[str], kinds: str, path: Path, line: int, what: str) -> list:
    if len(tokens) < len(kinds):
        raise DataError(
            path, f"{what}: expected at least {len(kinds)} fields, got {len(tokens)}", line
        )
    out = []
    for tok, kind in zip(tokens, kinds):
        try:
            out.append(int(tok) if kind == "i" else float(tok) if kind == "f" else tok)
        except ValueError:
            expected = "an integer" if kind == "i" else "a number"
            raise DataError(path, f"{what}: {tok!r} is not {expected}", line) from None
    return out


def read_cameras_text(path: Path) -> dict[int, ColmapCamera]:
    cameras = {}
    for n, tok in _records(path):
        cid, model, width, height = _parse(tok, "isii", path, n, "camera")
        if model not in MODEL_IDS:
            raise DataError(
                path, f"unknown camera model {model!r} (known: {', '.join(MODEL_IDS)})", n
            )
        need = MODEL_IDS[model][1]
        params = _parse(tok[4:], "f" * need, path, n, f"{model} parameters")
        if len(tok) - 4 != need:
            raise DataError(path, f"the {model} model has {need} parameters, got {len(tok) - 4}", n)
        cameras[cid] = ColmapCamera(cid, model, width, height, np.array(params))
    return cameras


def read_images_text(path: Path) -> dict[int, ColmapImage]:
    images = {}
    lines = _content_lines(path)
    k = 0
    while k < len(lines):
        n, text = lines[k]
        k += 1
        if _skipped(text):
            continue
        tok = text.split()
        vals = _parse(tok, "ifffffffi", path, n, "image")
        if len(tok) < 10:
            raise DataError(path, "image: the NAME field is missing", n)
        name = " ".join(tok[9:])
        if k >= len(lines):
            raise DataError(path, f"image {vals[0]}: the POINTS2D line is missing", n + 1)
        n2, pts = lines[k]
        k += 1
        fields = pts.split()
        if len(fields) % 3:
            raise DataError(path, "POINTS2D must hold (X, Y, POINT3D_ID) triples", n2)
        try:
            arr = np.array([float(f) for f in fields]).reshape(-1, 3)
        except ValueError:
            raise DataError(path, "POINTS2D holds a value that is not a number", n2) from None
        images[vals[0]] = ColmapImage(
            vals[0],
            np.array(vals[1:5]),
            np.array(vals[5:8]),
            vals[8],
            name,
            arr[:, :2],
            arr[:, 2].astype(np.int64),
        )
    return images


def read_points_text(path: Path) -> dict[int, ColmapPoint]:
    points = {}
    for n, tok in _records(path):
        vals = _parse(tok, "ifffiiif", path, n, "point")
        track = tok[8:]
        if len(track) % 2:
            raise DataError(path, "TRACK must hold (IMAGE_ID, POINT2D_IDX) pairs", n)
        try:
            ids = np.array([int(t) for t in track], dtype=np.int64).reshape(-1, 2)
        except ValueError:
            raise DataError(path, "TRACK holds a value that is not an integer", n) from None
        points[vals[0]] = ColmapPoint(
            vals[0], np.array(vals[1:4]), np.array(vals[4:7]), vals[7], ids[:, 0], ids[:, 1]
        )
    return points


# --- binary ----------------------------------------------------------------------------
class _Reader:
    def __init__(self, path: Path) -> None:
        if not path.is_file():
            raise MissingFileError(path, "COLMAP model file not found")
        self.path, self.data, self.pos = path, path.read_bytes(), 0

    def read(self, fmt: str) -> tuple:
        size = struct.calcsize("<" + fmt)
        if self.pos + size > len(self.data):
            raise DataError(
                self.path,
                f"truncated binary file (needed {size} bytes at offset "
                f"{self.pos}, the file has {len(self.data)})",
            )
        out = struct.unpack_from("<" + fmt, self.data, self.pos)
        self.pos += size
        return out

    def string(self) -> str:
        end = self.data.find(b"\0", self.pos)
        if end < 0:
            raise DataError(self.path, "truncated binary file (unterminated image name)")
        out = self.data[self.pos : end].decode("utf-8")
        self.pos = end + 1
        return out


def read_cameras_binary(path: Path) -> dict[int, ColmapCamera]:
    r = _Reader(path)
    cameras = {}
    for _ in range(r.read("Q")[0]):
        cid, mid, width, height = r.read("iiQQ")
        if mid not in CAMERA_MODELS:
            raise DataError(path, f"unknown camera model id {mid} (camera {cid})")
        name, num = CAMERA_MODELS[mid]
        cameras[cid] = ColmapCamera(cid, name, width, height, np.array(r.read("d" * num)))
    return cameras


def read_images_binary(path: Path) -> dict[int, ColmapImage]:
    r = _Reader(path)
    images = {}
    for _ in range(r.read("Q")[0]):
        iid, *rest = r.read("idddddddi")
        name = r.string()
        (count,) = r.read("Q")
        flat = r.read("ddq" * count) if count else ()
        arr = np.array(flat, dtype=np.float64).reshape(-1, 3)
        ids = np.array(flat[2::3], dtype=np.int64)
        images[iid] = ColmapImage(
            iid, np.array(rest[:4]), np.array(rest[4:7]), rest[7], name, arr[:, :2], ids
        )
    return images


def read_points_binary(path: Path) -> dict[int, ColmapPoint]:
    r = _Reader(path)
    points = {}
    for _ in range(r.read("Q")[0]):
        pid, x, y, z, cr, cg, cb, err = r.read("QdddBBBd")
        (length,) = r.read("Q")
        track = np.array(r.read("ii" * length) if length else (), dtype=np.int64).reshape(-1, 2)
        points[pid] = ColmapPoint(
            pid, np.array([x, y, z]), np.array([cr, cg, cb]), err, track[:, 0], track[:, 1]
        )
    return points


# --- model -----------------------------------------------------------------------------
def find_model(path: str | os.PathLike[str]) -> tuple[Path, str]:
    """The folder holding ``cameras.{bin,txt}`` (``path``, ``path/sparse`` or
    ``path/sparse/0``) and the extension to read (binary wins when both exist)."""
    root = Path(path)
    for folder in (root, root / "sparse", root / "sparse" / "0"):
        for ext in (".bin", ".txt"):
            if all((folder / f"{n}{ext}").is_file() for n in ("cameras", "images", "points3D")):
                return folder, ext
    raise MissingFileError(
        root / "cameras.txt",
        "no COLMAP model here (looked for "
        "cameras/images/points3D .bin or .txt in it, sparse/ and sparse/0/)",
    )


def read_model(path: str | os.PathLike[str], ext: str | None = None) -> ColmapModel:
    """Reads a sparse model from a folder (see :func:`find_model`)."""
    folder, found = find_model(path) if ext is None else (Path(path), ext)
    if found == ".bin":
        cams = read_cameras_binary(folder / "cameras.bin")
        imgs = read_images_binary(folder / "images.bin")
        pts = read_points_binary(folder / "points3D.bin")
    else:
        cams = read_cameras_text(folder / "cameras.txt")
        imgs = read_images_text(folder / "images.txt")
        pts = read_points_text(folder / "points3D.txt")
    for img in imgs.values():
        if img.camera_id not in cams:
            raise DataError(
                folder / f"images{found}",
                f"image {img.id} ({img.name}) uses camera {img.camera_id}, which "
                f"cameras{found} does not define",
            )
    return ColmapModel(cams, imgs, pts, folder, found)


def write_model(model: ColmapModel, folder: str | os.PathLike[str], ext: str = ".txt") -> Path:
    """Writes a model as text (``.txt``) or binary (``.bin``), each file atomically."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if ext == ".txt":
        cams = "".join(
            f"{c.id} {c.model} {c.width} {c.height} "
            + " ".join(repr(float(p)) for p in c.params)
            + "\n"
            for c in model.cameras.values()
        )
        imgs = []
        for i in model.images.values():
            head = " ".join(repr(float(v)) for v in (*i.qvec, *i.tvec))
            pts = " ".join(
                f"{x!r} {y!r} {int(p)}" for (x, y), p in zip(i.xys.tolist(), i.point3D_ids.tolist())
            )
            imgs.append(f"{i.id} {head} {i.camera_id} {i.name}\n{pts}\n")
        points = []
        for p in model.points.values():
            track = " ".join(f"{int(a)} {int(b)}" for a, b in zip(p.image_ids, p.point2D_idxs))
            xyz = " ".join(repr(float(v)) for v in p.xyz)
            rgb = " ".join(str(int(v)) for v in p.rgb)
            points.append(f"{p.id} {xyz} {rgb} {float(p.error)!r} {track}\n")
        for name, text in (
            ("cameras", cams),
            ("images", "".join(imgs)),
            ("points3D", "".join(points)),
        ):
            with atomic_path(folder / f"{name}.txt") as tmp:
                tmp.write_text(f"# written by mvskit\n{text}", encoding="utf-8")
        return folder
    if ext != ".bin":
        raise ValueError(f"ext must be '.txt' or '.bin', got {ext!r}")
    out = [struct.pack("<Q", len(model.cameras))]
    for c in model.cameras.values():
        out.append(struct.pack("<iiQQ", c.id, MODEL_IDS[c.model][0], c.width, c.height))
        out.append(struct.pack(f"<{len(c.params)}d", *c.params))
    with atomic_path(folder / "cameras.bin") as tmp:
        tmp.write_bytes(b"".join(out))
    out = [struct.pack("<Q", len(model.images))]
    for i in model.images.values():
        out.append(struct.pack("<idddddddi", i.id, *i.qvec, *i.tvec, i.camera_id))
        out.append(i.name.encode("utf-8") + b"\0")
        out.append(struct.pack("<Q", len(i.point3D_ids)))
        for (x, y), p in zip(i.xys.tolist(), i.point3D_ids.tolist()):
            out.append(struct.pack("<ddq", x, y, p))
    with atomic_path(folder / "images.bin") as tmp:
        tmp.write_bytes(b"".join(out))
    out = [struct.pack("<Q", len(model.points))]
    for p in model.points.values():
        out.append(struct.pack("<QdddBBBd", p.id, *p.xyz, *(int(v) for v in p.rgb), float(p.error)))
        out.append(struct.pack("<Q", len(p.image_ids)))
        for a, b in zip(p.image_ids, p.point2D_idxs):
            out.append(struct.pack("<ii", int(a), int(b)))
    with atomic_path(folder / "points3D.bin") as tmp:
        tmp.write_bytes(b"".join(out))
    return folder
