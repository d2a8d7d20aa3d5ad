"""Split list files: one scan name per line (``#`` starts a comment)."""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from mvskit.io.errors import DataError, MissingFileError, read_text_file
from mvskit.io.output import atomic_write_text


def read_list(path: str | os.PathLike[str]) -> list[str]:
    """Scan names of a list file, in order; blank lines and comments are skipped."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "list file not found")
    names: list[str] = []
    for n, line in enumerate(read_text_file(path, "list").splitlines(), start=1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        if len(text.split()) != 1:
            raise DataError(path, f"expected one scan name per line, got {text!r}", n)
        if text in names:
            raise DataError(path, f"scan {text!r} is listed twice", n)
        names.append(text)
    if not names:
        raise DataError(path, "the list file names no scan")
    return names


def write_list(path: str | os.PathLike[str], names: Iterable[str]) -> Path:
    """Writes a list file atomically."""
    path = Path(path)
    atomic_write_text(path, "".join(f"{n}\n" for n in names))
    return path
