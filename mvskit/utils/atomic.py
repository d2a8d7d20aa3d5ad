"""Atomic file writes: write to a temporary file in the target's folder, then rename.

A reader never sees a half-written file, and a failure leaves the previous file intact.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

#: output root (resolved) -> the folder that holds the temporary files of writes below it,
#: while :func:`mvskit.io.output.scratch` is active for that root
SCRATCH_FOLDERS: dict[Path, Path] = {}


def temp_file(target: str | os.PathLike[str], suffix: str = ".tmp") -> Path:
    """A new empty temporary file for the contents of ``target``: in the scratch folder of
    the active output root that holds ``target`` (:data:`SCRATCH_FOLDERS`), else next to it
    as ``.NAME.XXXX.tmp``."""
    path = Path(target)
    path.parent.mkdir(parents=True, exist_ok=True)
    resolved = path.parent.resolve() / path.name
    folder = path.parent
    for root, where in SCRATCH_FOLDERS.items():
        if resolved.is_relative_to(root):
            folder = where
            break
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=folder)
    os.close(fd)
    return Path(name)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yields a temporary path (:func:`temp_file`) that replaces ``path`` when the block
    succeeds; on any error it is removed and ``path`` is left as it was.

    >>> with atomic_path("out.ply") as tmp:  # doctest: +SKIP
    ...     write_ply(tmp, points)
    """
    target = Path(path)
    tmp = temp_file(target)
    try:
        yield tmp
        # mkstemp creates 0600 files; give the result the mode a plain open() would
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def process_alive(pid: int) -> bool:
    """Whether process ``pid`` runs (this one does): the owner of a temporary file or
    folder named after it, which must not be swept while it lives."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # runs, as another user
        return True
    return True


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
