"""Random bytes and mutated valid files never make the cam, pair, PFM or PLY readers raise
anything but mvskit's own :class:`~mvskit.io.errors.DataError`."""

from __future__ import annotations

import contextlib
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from mvskit.io import (
    DataError,
    encode_pfm,
    format_cam,
    format_pair,
    read_cam,
    read_pair,
    read_pfm,
    read_ply,
    write_ply,
)

_CAM = format_cam(
    np.array([[500.0, 0, 32], [0, 500, 24], [0, 0, 1]], dtype=np.float32),
    np.eye(4, dtype=np.float32),
    400.0,
    2.5,
    192,
    877.5,
).encode()
_PAIR = format_pair([(0, [1, 2]), (1, [0, 2]), (2, [1, 0])]).encode()
_PFM = encode_pfm(np.arange(12, dtype=np.float32).reshape(3, 4))


def _ply() -> bytes:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "c.ply"
        write_ply(path, np.arange(12, dtype=np.float32).reshape(4, 3), np.zeros((4, 3), np.uint8))
        return path.read_bytes()


_PLY = _ply()

READERS: dict[str, tuple[Callable[[Path], Any], bytes, str]] = {
    "cam": (read_cam, _CAM, "_cam.txt"),
    "pair": (read_pair, _PAIR, ".txt"),
    "pfm": (read_pfm, _PFM, ".pfm"),
    "ply": (read_ply, _PLY, ".ply"),
}


@st.composite
def mutated(draw: st.DrawFn, valid: bytes) -> bytes:
    """A valid file with a few bytes replaced, inserted or cut off."""
    data = bytearray(valid)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["replace", "insert", "truncate"]))
        at = draw(st.integers(0, max(len(data) - 1, 0)))
        if op == "replace" and data:
            data[at] = draw(st.integers(0, 255))
        elif op == "insert":
            data[at:at] = draw(st.binary(min_size=1, max_size=8))
        else:
            del data[at:]
    return bytes(data)


def _read(kind: str, data: bytes) -> None:
    reader, _valid, suffix = READERS[kind]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"f{suffix}"
        path.write_bytes(data)
        with contextlib.suppress(DataError):
            reader(path)


inputs = st.sampled_from(sorted(READERS)).flatmap(
    lambda kind: st.tuples(st.just(kind), st.binary(max_size=300) | mutated(READERS[kind][1]))
)


@given(inputs)
def test_readers_raise_only_data_errors(case: tuple[str, bytes]) -> None:
    _read(*case)


def test_the_valid_files_read() -> None:
    for reader, valid, suffix in READERS.values():
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / f"f{suffix}"
            path.write_bytes(valid)
            reader(path)
