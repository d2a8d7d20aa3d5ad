"""MVSNet camera files: round trips and every kind of bad file."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from mvskit.io import Camera, DataError, MissingFileError, read_cam, write_cam

GOOD = """extrinsic
0.9137699987 0.1043872025 -0.3925910104 295.690492
-0.0546391248 0.9892212498 0.135852438 -124.6071677
0.4025406259 -0.1026870529 0.9096243255 -315.4998997
0 0 0 1

intrinsic
2893.083248 0 822.9030704
0 2879.345994 620.4501045
0 0 1

425.0 2.5
"""


def write(tmp_path: Path, text: str, name: str = "00000000_cam.txt") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_reads_float32_like_the_official_reader(tmp_path: Path) -> None:
    cam = read_cam(write(tmp_path, GOOD))
    assert cam.K.dtype == np.float32 and cam.cam_from_world.dtype == np.float32
    assert cam.K[0, 0] == np.float32(float("2893.083248"))
    assert cam.cam_from_world[2, 3] == np.float32(float("-315.4998997"))
    assert (cam.depth_min, cam.depth_interval, cam.num_depth, cam.depth_max) == (
        425.0,
        2.5,
        None,
        None,
    )
    R = cam.cam_from_world[:3, :3].astype(np.float64)
    np.testing.assert_allclose(cam.center, -R.T @ cam.cam_from_world[:3, 3], rtol=1e-12)


def test_four_value_depth_line_and_trailing_text(tmp_path: Path) -> None:
    text = GOOD.replace("425.0 2.5", "425.0 2.5 192 905.0 ") + "\nanything after is ignored\n"
    cam = read_cam(write(tmp_path, text))
    assert cam.depth_line == (425.0, 2.5, 192.0, 905.0)
    assert cam.num_depth == 192 and cam.depth_max == 905.0


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_write_read_round_trip(tmp_path: Path, dtype: type) -> None:
    rng = np.random.default_rng(0)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    E = np.eye(4)
    E[:3, :3], E[:3, 3] = R, rng.normal(size=3) * 300
    K = np.array([[1234.5678, 0.25, 400.125], [0, 1230.0, 299.5], [0, 0, 1]])
    path = write_cam(tmp_path / "c.txt", K.astype(dtype), E.astype(dtype), 412.5, 2.25, 192, 844.5)
    cam = read_cam(path)
    np.testing.assert_array_equal(cam.K, K.astype(np.float32))
    np.testing.assert_array_equal(cam.cam_from_world, E.astype(np.float32))
    assert cam.depth_line == (412.5, 2.25, 192.0, 844.5)
    again = write_cam(tmp_path / "d.txt", cam)
    assert again.read_text() == path.read_text() or dtype is np.float64


def test_write_is_checked_and_leaves_nothing_on_failure(tmp_path: Path) -> None:
    target = tmp_path / "bad_cam.txt"
    with pytest.raises(DataError, match="rotation"):
        write_cam(target, np.eye(3), np.diag([2.0, 1, 1, 1]), 1.0, 0.1)
    assert list(tmp_path.iterdir()) == []


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(MissingFileError) as err:
        read_cam(tmp_path / "nope_cam.txt")
    assert "nope_cam.txt" in str(err.value)
    assert isinstance(err.value, FileNotFoundError)


#: The edited copies of GOOD are in bad_cams.toml; these two are no edit of it.
BAD: dict[str, tuple[str, str, int | None]] = {
    "truncated": (GOOD.split("intrinsic")[0], "truncated", None),
    "empty file": ("\n\n", "empty camera file", None),
}
for _name, _edit in tomllib.loads((Path(__file__).parent / "bad_cams.toml").read_text()).items():
    _text = GOOD.replace(_edit["replace"], _edit["with"])
    BAD[_name] = (_text, _edit["message"], _edit.get("line"))


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_camera_files_name_file_and_line(tmp_path: Path, case: str) -> None:
    text, fragment, line = BAD[case]
    path = write(tmp_path, text, "00000007_cam.txt")
    with pytest.raises(DataError) as err:
        read_cam(path)
    message = str(err.value)
    assert str(path) in message and fragment in message
    assert err.value.path == path
    if line is not None:
        assert err.value.line == line and f"{path}:{line}:" in message


def test_depth_line_optional_when_asked(tmp_path: Path) -> None:
    cam = read_cam(write(tmp_path, GOOD.replace("425.0 2.5", "0.0 0.0 0.0 0.0")), check_depth=False)
    assert isinstance(cam, Camera) and cam.depth_min == 0.0
    cam = read_cam(write(tmp_path, GOOD.replace("425.0 2.5\n", "")), check_depth=False)
    assert cam.depth_min is None
