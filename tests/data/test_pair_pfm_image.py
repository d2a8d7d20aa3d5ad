"""pair.txt, PFM, images, masks and list files: round trips and bad inputs."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

from mvskit.io import (
    DataError,
    MissingFileError,
    ViewPair,
    image_size,
    read_image,
    read_list,
    read_mask,
    read_pair,
    read_pfm,
    write_image,
    write_list,
    write_mask,
    write_pair,
    write_pfm,
)
from mvskit.io.pfm import pfm_size

PAIR = "3\n0\n2 1 10.5 2 3.0\n1\n2 0 10.5 2 1.0\n2\n1 0 3.0\n"


def test_pair_reads_and_unpacks(tmp_path: Path) -> None:
    path = tmp_path / "pair.txt"
    path.write_text(PAIR)
    pairs = read_pair(path)
    assert [(ref, src) for ref, src in pairs] == [(0, [1, 2]), (1, [0, 2]), (2, [0])]
    assert pairs[0].scores == (10.5, 3.0) and pairs[2].line == 6
    written = write_pair(tmp_path / "again.txt", pairs)
    assert read_pair(written) == pairs
    write_pair(tmp_path / "plain.txt", [(4, [5, 6]), ViewPair(5, (4,))])
    assert [tuple(p) for p in read_pair(tmp_path / "plain.txt")] == [(4, [5, 6]), (5, [4])]


BAD_PAIRS = {
    "truncated": ("3\n0\n2 1 10.5 2 3.0\n1\n", "truncated", 4),
    "count mismatch": ("1\n0\n3 1 10.5 2 3.0\n", "expected 3 source views", 3),
    "not a number": ("1\n0\n1 x 10.5\n", "integer view id", 3),
    "negative id": ("1\n0\n1 -4 10.5\n", "non-negative", 3),
    "duplicate ref": ("2\n0\n1 1 1\n0\n1 1 1\n", "listed twice", 4),
    "self source": ("1\n0\n1 0 1\n", "its own source", 3),
    "extra entries": ("1\n0\n1 1 1\n1\n1 0 1\n", "more entries", 4),
    "bad header": ("three\n", "number of views", 1),
    "empty": ("", "empty pair file", None),
}


@pytest.mark.parametrize("case", sorted(BAD_PAIRS))
def test_bad_pair_files(tmp_path: Path, case: str) -> None:
    text, fragment, line = BAD_PAIRS[case]
    path = tmp_path / "pair.txt"
    path.write_text(text)
    with pytest.raises(DataError) as err:
        read_pair(path)
    assert str(path) in str(err.value) and fragment in str(err.value)
    assert err.value.line == line


def test_missing_pair(tmp_path: Path) -> None:
    with pytest.raises(MissingFileError, match="pair.txt"):
        read_pair(tmp_path / "pair.txt")


@pytest.mark.parametrize("shape", [(5, 7), (4, 6, 3)])
def test_pfm_round_trip_and_opencv_agrees(tmp_path: Path, shape: tuple[int, ...]) -> None:
    arr = np.random.default_rng(1).normal(size=shape).astype(np.float32)
    path = write_pfm(tmp_path / "d.pfm", arr)
    np.testing.assert_array_equal(read_pfm(path), arr)
    assert pfm_size(path) == shape[:2]
    theirs = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if arr.ndim == 3:
        theirs = theirs[:, :, ::-1]  # OpenCV returns BGR
    np.testing.assert_array_equal(theirs, arr)
    cv2.imwrite(str(tmp_path / "cv.pfm"), arr if arr.ndim == 2 else arr[:, :, ::-1])
    np.testing.assert_array_equal(read_pfm(tmp_path / "cv.pfm"), arr)


def test_pfm_big_endian(tmp_path: Path) -> None:
    arr = np.arange(6, dtype=np.float32).reshape(2, 3)
    path = tmp_path / "be.pfm"
    path.write_bytes(b"Pf\n3 2\n1.0\n" + np.flipud(arr).astype(">f4").tobytes())
    np.testing.assert_array_equal(read_pfm(path), arr)


BAD_PFMS = {
    "magic": (b"P6\n3 2\n-1\n" + bytes(24), "not a PFM"),
    "size": (b"Pf\n3 x\n-1\n" + bytes(24), "WIDTH HEIGHT"),
    "zero size": (b"Pf\n0 2\n-1\n", "must be positive"),
    "scale": (b"Pf\n3 2\n0\n" + bytes(24), "non-zero"),
    "truncated": (b"Pf\n3 2\n-1\n" + bytes(20), "truncated PFM data"),
    "no header": (b"Pf", "header"),
}


@pytest.mark.parametrize("case", sorted(BAD_PFMS))
def test_bad_pfm(tmp_path: Path, case: str) -> None:
    data, fragment = BAD_PFMS[case]
    path = tmp_path / "00000003.pfm"
    path.write_bytes(data)
    with pytest.raises(DataError) as err:
        read_pfm(path)
    assert str(path) in str(err.value) and fragment in str(err.value)
    if case in ("magic", "size", "zero size", "no header"):  # the first two header lines
        with pytest.raises(DataError, match=fragment):
            pfm_size(path)


def test_pfm_rejects_bad_arrays(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="expected an"):
        write_pfm(tmp_path / "x.pfm", np.zeros((2, 3, 2)))
    assert not list(tmp_path.iterdir())


def test_image_round_trip_and_content_sniffing(tmp_path: Path) -> None:
    img = np.random.default_rng(2).integers(0, 256, size=(6, 9, 3), dtype=np.uint8)
    png = write_image(tmp_path / "a.png", img)
    np.testing.assert_array_equal(read_image(png), img)
    assert image_size(png) == (6, 9)
    disguised = tmp_path / "00000000.jpg"  # PNG data under a .jpg name
    disguised.write_bytes(png.read_bytes())
    np.testing.assert_array_equal(read_image(disguised), img)
    grey = write_image(tmp_path / "g.png", img[:, :, 0])
    np.testing.assert_array_equal(read_image(grey), np.repeat(img[:, :, :1], 3, axis=2))
    jpg = write_image(tmp_path / "b.jpg", img)
    assert read_image(jpg).shape == (6, 9, 3)


def test_bad_images(tmp_path: Path) -> None:
    with pytest.raises(MissingFileError, match="gone.png"):
        read_image(tmp_path / "gone.png")
    junk = tmp_path / "junk.jpg"
    junk.write_bytes(b"not an image")
    with pytest.raises(DataError, match="junk.jpg"):
        read_image(junk)
    png = write_image(tmp_path / "t.png", np.zeros((64, 64, 3), np.uint8) + 7)
    cut = tmp_path / "cut.png"
    cut.write_bytes(png.read_bytes()[:-40])
    with pytest.raises(DataError, match="cut.png"):
        read_image(cut)
    cv2.imwrite(str(tmp_path / "deep.png"), np.zeros((4, 4), np.uint16))
    with pytest.raises(DataError, match="deep.png.*pixel format"):
        read_image(tmp_path / "deep.png")


def test_masks(tmp_path: Path) -> None:
    mask = np.random.default_rng(3).random((5, 8)) > 0.5
    path = write_mask(tmp_path / "m.png", mask)
    np.testing.assert_array_equal(read_mask(path), mask)
    grey = np.array([[0, 10, 11, 200]], np.uint8)
    write_image(tmp_path / "v.png", grey)
    np.testing.assert_array_equal(read_mask(tmp_path / "v.png"), [[False, False, True, True]])
    Image.fromarray(mask).convert("1").save(tmp_path / "bits.png")  # a 1-bit PNG
    assert Image.open(tmp_path / "bits.png").mode == "1"
    np.testing.assert_array_equal(read_mask(tmp_path / "bits.png"), mask)


def test_list_files(tmp_path: Path) -> None:
    path = write_list(tmp_path / "train.txt", ["scan1", "scan4"])
    assert read_list(path) == ["scan1", "scan4"]
    path.write_text("scan1\n# comment\n\nscan1\n")
    with pytest.raises(DataError, match="listed twice"):
        read_list(path)
    path.write_text("\n")
    with pytest.raises(DataError, match="no scan"):
        read_list(path)
