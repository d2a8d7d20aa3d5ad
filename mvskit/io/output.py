"""Output folders: checked before work, temporary files in one place, a marker of what
mvskit wrote.

- :func:`check_writable` refuses an output that cannot be written (a path below a regular
  file, a read-only or full file system, no permission), by really creating and removing a
  probe file in the nearest existing folder, before any work is done.
- Temporary files of an output folder live in ``OUT/.mvskit-tmp/<pid>-<token>/`` while
  :func:`scratch` is active (:func:`atomic_path` and :class:`~mvskit.io.ply.PlyWriter` put
  them there); the folder is removed on every exit Python sees (an error, Ctrl-C, SIGTERM
  under the CLI), and the folders of processes that no longer run (killed with SIGKILL) are
  swept the next time any mvskit command writes into ``OUT``.
- ``OUT/.mvskit-output.json`` (:class:`OutputFolder`) records the command and the entries
  (files or folders directly in ``OUT``) that mvskit wrote, so that ``--overwrite``
  removes exactly those and refuses a folder that is not an mvskit output.
"""

from __future__ import annotations

import atexit
import contextlib
import json
import os
import secrets
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from mvskit.io.errors import OutputError
from mvskit.utils.atomic import (
    SCRATCH_FOLDERS,
    atomic_path,
    atomic_write_bytes,
    atomic_write_text,
    process_alive,
    temp_file,
)

MARKER = ".mvskit-output.json"
SCRATCH = ".mvskit-tmp"

#: output root (resolved) -> this process's scratch folder in it (shared with the writers)
_ACTIVE = SCRATCH_FOLDERS
#: output roots (resolved) this process created: removed again if nothing was written
_CREATED: set[Path] = set()


def _make_root(root: Path) -> None:
    key = root.resolve()
    if not key.exists():
        _CREATED.add(key)
    root.mkdir(parents=True, exist_ok=True)


def _drop_if_unused(key: Path) -> None:
    """Removes an output folder this process created when a failure left nothing in it
    but the marker (which then lists only what was never written)."""
    if key not in _CREATED or not key.is_dir():
        return
    names = {p.name for p in key.iterdir()}
    if names <= {MARKER, SCRATCH}:
        with contextlib.suppress(OSError):
            (key / MARKER).unlink(missing_ok=True)
            key.rmdir()
        _CREATED.discard(key)


def _nearest_existing(path: Path) -> Path:
    probe = path
    while not os.path.lexists(probe) and probe.parent != probe:
        probe = probe.parent
    return probe


def check_writable(path: str | os.PathLike[str], *, folder: bool = True, flag: str = "") -> Path:
    """Raises :class:`OutputError` unless ``path`` can be created (or written) there.

    Args:
        folder: ``path`` is an output folder (an existing regular file is refused); else an
            output file (an existing folder is refused).
        flag: the option that named the path, for the message (``--out``).
    """
    target = Path(path)
    name = f"{flag} {target}" if flag else str(target)
    existing = _nearest_existing(target)
    if existing == target:
        if folder and not target.is_dir():
            raise OutputError(name, "exists and is not a folder (expected an output folder)")
        if not folder and target.is_dir():
            raise OutputError(name, "is a folder (expected an output file)")
        where = target if folder else target.parent
    elif not existing.is_dir():
        raise OutputError(
            name, f"cannot be created: {existing} is a file, not a folder (choose another path)"
        )
    else:
        where = existing
    try:
        fd, probe = tempfile.mkstemp(prefix=".mvskit-probe-", dir=where)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(
            name, f"cannot write in {where} ({exc.strerror or exc}); choose a writable folder"
        ) from None
    return target


# ----------------------------------------------------------------------------- scratch


def sweep_stale(root: str | os.PathLike[str]) -> list[Path]:
    """Removes the temporary folders that processes which no longer run left in
    ``root/.mvskit-tmp``; returns them."""
    base = Path(root) / SCRATCH
    removed: list[Path] = []
    if not base.is_dir():
        return removed
    mine = set(_ACTIVE.values())
    for child in base.iterdir():
        pid_text = child.name.split("-", 1)[0]
        pid = int(pid_text) if pid_text.isdigit() else None
        if pid is None or not process_alive(pid) or (pid == os.getpid() and child not in mine):
            _remove(child)
            removed.append(child)
    with contextlib.suppress(OSError):
        base.rmdir()  # only when empty
    return removed


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()


def _release(root: Path) -> None:
    folder = _ACTIVE.pop(root, None)
    if folder is not None:
        shutil.rmtree(folder, ignore_errors=True)
        with contextlib.suppress(OSError):
            folder.parent.rmdir()


@atexit.register
def _release_all() -> None:
    for root in list(_ACTIVE):
        _release(root)


@contextlib.contextmanager
def scratch(root: str | os.PathLike[str]) -> Iterator[Path]:
    """Makes ``root/.mvskit-tmp/<pid>-<token>/`` this process's place for the temporary
    files of writes below ``root`` (after sweeping stale ones), and removes it at the end.
    Re-entering for the same root reuses the active folder."""
    key = Path(root).resolve()
    if key in _ACTIVE:
        yield _ACTIVE[key]
        return
    folder = key / SCRATCH / f"{os.getpid()}-{secrets.token_hex(4)}"
    # everything from the root's creation on is inside the try, and the folder is
    # registered before it exists: a signal at any point (SIGTERM raises under the CLI)
    # still removes what this call made
    try:
        _make_root(key)
        sweep_stale(key)
        _ACTIVE[key] = folder
        folder.mkdir(parents=True)
        yield folder
    finally:
        _release(key)
        _drop_if_unused(key)


# ----------------------------------------------------------------------------- marker
class OutputFolder:
    """The marker ``ROOT/.mvskit-output.json`` of an mvskit output folder.

    It holds ``command`` (what wrote the folder), ``entries`` (the names directly in
    ``ROOT`` that mvskit wrote) and ``finished`` (the entries that are complete, e.g.
    the scans of an ``infer`` run that ended before a kill).
    """

    def __init__(self, root: str | os.PathLike[str], command: str) -> None:
        self.root = Path(root)
        self.command = command

    @property
    def marker(self) -> Path:
        return self.root / MARKER

    def read(self) -> dict[str, Any] | None:
        """The marker's contents, ``None`` when there is none (or it is unreadable)."""
        try:
            data = json.loads(self.marker.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        return data if isinstance(data, dict) else None

    def entries(self) -> list[str]:
        data = self.read() or {}
        return [str(e) for e in data.get("entries", [])]

    def finished(self) -> list[str]:
        data = self.read() or {}
        return [str(e) for e in data.get("finished", [])]

    def _write(self, data: dict[str, Any]) -> None:
        with atomic_path(self.marker) as tmp:
            tmp.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")

    def record(self, names: Iterable[str], *, finished: Iterable[str] = ()) -> None:
        """Adds ``names`` to the entries (and ``finished`` to the finished ones)."""
        data = self.read() or {"written_by": "mvskit", "command": self.command}
        entries = list(dict.fromkeys([*data.get("entries", []), *names, *finished]))
        done = list(dict.fromkeys([*data.get("finished", []), *finished]))
        _make_root(self.root)
        self._write({**data, "entries": entries, "finished": done})

    def earlier_results(self, names: Iterable[str] | None = None) -> list[str]:
        """The entries of an earlier run that exist (of ``names`` only, when given)."""
        wanted = None if names is None else set(names)
        return [
            e
            for e in self.entries()
            if (wanted is None or e in wanted) and os.path.lexists(self.root / e)
        ]

    def prepare(
        self,
        produces: Iterable[str],
        *,
        overwrite: bool = False,
        resume: bool = False,
        flag: str = "--out",
        resumable: bool = False,
    ) -> list[str]:
        """Checks ``ROOT`` before a command writes ``produces`` into it; returns the
        entries finished by an earlier run that ``resume`` keeps.

        - a new or empty folder: fine;
        - earlier results of mvskit there: refused unless ``overwrite`` (they are
          removed, and nothing else) or ``resume`` (the finished ones are kept);
        - names of ``produces`` there that mvskit did not write: refused, always
          (``overwrite`` deletes only mvskit's own files).

        Raises:
            OutputError: as above, naming the folder and the flag to pass.
        """
        check_writable(self.root, folder=True, flag=flag)
        names = list(produces)
        where = f"{flag} {self.root}" if flag else str(self.root)
        if not self.root.is_dir():
            return []
        ours = set(self.entries())
        foreign = sorted(n for n in names if os.path.lexists(self.root / n) and n not in ours)
        if foreign:
            shown = ", ".join(foreign[:5]) + (" ..." if len(foreign) > 5 else "")
            raise OutputError(
                where,
                f"already holds {shown}, which mvskit did not write here (no {MARKER} "
                f"lists it); --overwrite never deletes such files: choose another output "
                f"folder or move them away",
            )
        earlier = self.earlier_results()
        if not earlier:
            return []
        if overwrite:
            for name in earlier:
                _remove(self.root / name)
            data = self.read() or {}
            self._write({**data, "command": self.command, "entries": [], "finished": []})
            return []
        if resume and resumable:
            return [e for e in self.finished() if e in earlier]
        shown = ", ".join(earlier[:5]) + (" ..." if len(earlier) > 5 else "")
        command = (self.read() or {}).get("command", "mvskit")
        hint = "pass --overwrite to replace them"
        if resumable:
            hint += ", or --resume to keep the finished ones and do the rest"
        raise OutputError(
            where,
            f"holds the results of an earlier `mvskit {command}` ({shown}); {hint}",
        )


def prepare_output_file(path: str | os.PathLike[str], *, overwrite: bool, flag: str) -> Path:
    """Checks an output file: writable, and not there already unless ``overwrite``."""
    target = check_writable(path, folder=False, flag=flag)
    if target.exists() and not overwrite:
        raise OutputError(
            f"{flag} {target}" if flag else target,
            "exists (an earlier result); pass --overwrite to replace it",
        )
    return target


__all__ = [
    "MARKER",
    "SCRATCH",
    "OutputFolder",
    "atomic_path",
    "atomic_write_bytes",
    "atomic_write_text",
    "check_writable",
    "prepare_output_file",
    "scratch",
    "sweep_stale",
    "temp_file",
]
