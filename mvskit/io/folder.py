"""Writing a whole output folder atomically: build it in a temporary folder next to the
target, then rename it into place, so a failure half-way leaves nothing behind (and an
existing folder, when replacing it, untouched).

The folder gets the marker of :class:`~mvskit.io.output.OutputFolder` (listing all it
holds), and ``overwrite`` replaces only a folder that mvskit wrote and that holds nothing
else: a folder without the marker, or with files the marker does not list, is refused.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from mvskit.io.errors import OutputError, OutputExistsError
from mvskit.io.output import MARKER, SCRATCH, OutputFolder, check_writable
from mvskit.utils.atomic import process_alive


def _check_replaceable(target: Path, command: str) -> None:
    marker = OutputFolder(target, command)
    if marker.read() is None:
        raise OutputError(
            target,
            f"exists and is not an mvskit output (no {MARKER}); --overwrite replaces only "
            f"folders mvskit wrote: choose another folder or remove it yourself",
        )
    listed = set(marker.entries()) | {MARKER, SCRATCH}
    foreign = sorted(p.name for p in target.iterdir() if p.name not in listed)
    if foreign:
        shown = ", ".join(foreign[:5]) + (" ..." if len(foreign) > 5 else "")
        raise OutputError(
            target,
            f"holds {shown}, which mvskit did not write; --overwrite would delete it: "
            f"move it away first, or choose another folder",
        )


@contextlib.contextmanager
def atomic_folder(
    path: str | os.PathLike[str], overwrite: bool = False, command: str = "mvskit"
) -> Iterator[Path]:
    """Yields an empty temporary folder that becomes ``path`` when the block succeeds.

    Args:
        command: the command that writes it (recorded in the marker).

    Raises:
        OutputError: ``path`` exists and ``overwrite`` is false, it is not a folder, or
            it is not an mvskit output (checked before the block runs, so no work is
            wasted); or its parent cannot be written.
    """
    target = Path(path)
    if target.exists() and not target.is_dir():
        raise OutputError(target, "exists and is not a folder (expected an output folder)")
    if target.exists() and not overwrite:
        raise OutputExistsError(target, "already exists; pass --overwrite to replace it")
    if target.exists():
        _check_replaceable(target, command)
    check_writable(target.parent, folder=True)
    target.parent.mkdir(parents=True, exist_ok=True)
    for stale in target.parent.glob(f".{glob_escape(target.name)}.*.tmp"):
        if stale.is_dir() and not _in_use(stale, target.name):
            shutil.rmtree(stale, ignore_errors=True)
    tmp = Path(
        tempfile.mkdtemp(prefix=f".{target.name}.{os.getpid()}.", suffix=".tmp", dir=target.parent)
    )
    try:
        yield tmp
        entries = sorted(p.name for p in tmp.iterdir() if p.name != MARKER)
        OutputFolder(tmp, command).record(entries, finished=entries)
        if target.exists():
            old = Path(
                tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".old", dir=target.parent)
            )
            old.rmdir()
            os.replace(target, old)
            os.replace(tmp, target)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def glob_escape(name: str) -> str:
    return "".join(f"[{c}]" if c in "*?[" else c for c in name)


def _in_use(folder: Path, name: str) -> bool:
    """Whether the process that named ``.NAME.<pid>.XXXX.tmp`` still runs."""
    pid_text = folder.name[len(name) + 2 :].split(".", 1)[0]
    if not pid_text.isdigit():
        return False
    return process_alive(int(pid_text))
