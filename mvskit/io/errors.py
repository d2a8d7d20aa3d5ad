"""Errors raised by the dataset readers, and problem reports that collect many of them.

Every message starts with the file (and, where it is known, the 1-based line) it is about,
``path:line: what is wrong (what was expected)``, so a user can open the file and fix it.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path


def _where(path: str | os.PathLike[str] | None, line: int | None) -> str:
    if path is None:
        return ""
    return f"{path}:{line}: " if line is not None else f"{path}: "


class DataError(ValueError):
    """A dataset file is missing, malformed or holds values that cannot be right.

    Attributes:
        path: the file the problem is about (``None`` when it is not about one file).
        line: the 1-based line in that file, when the problem sits on one line.
        reason: the message without the location.
    """

    def __init__(
        self, path: str | os.PathLike[str] | None, reason: str, line: int | None = None
    ) -> None:
        self.path = Path(path) if path is not None else None
        #: ``path`` as given, when it was a string (torch's re-raise of a worker's error
        #: passes its whole traceback text as the one argument)
        self.given = path if isinstance(path, str) else None
        self.line = line
        self.reason = reason
        self.message = f"{_where(path, line)}{reason}"
        super().__init__(self.message)

    def __str__(self) -> str:
        return self.message


class MissingFileError(DataError, FileNotFoundError):
    """A file the dataset layout requires does not exist."""

    def __init__(self, path: str | os.PathLike[str], reason: str = "file not found") -> None:
        DataError.__init__(self, path, reason)
        self.filename = str(path)


@dataclass(frozen=True)
class Problem:
    """One finding of a dataset check.

    Attributes:
        path: the file concerned (``None`` for dataset-wide findings).
        message: what is wrong and what was expected.
        line: 1-based line in ``path`` when known.
        severity: ``"error"`` (the data cannot be used as it is) or ``"warning"`` (it can,
            but the result is probably not what was meant).
    """

    path: Path | None
    message: str
    line: int | None = None
    severity: str = "error"

    @classmethod
    def from_error(cls, err: DataError, severity: str = "error") -> Problem:
        return cls(err.path, err.reason, err.line, severity)

    def __str__(self) -> str:
        return f"{self.severity}: {_where(self.path, self.line)}{self.message}"


class DatasetError(DataError):
    """Several problems found at once (a dataset with problems in several scans reports all
    of them). ``problems`` holds each one; the message lists them."""

    def __init__(self, problems: Sequence[Problem], root: str | os.PathLike[str] | None = None):
        self.problems = list(problems)
        errors = [p for p in self.problems if p.severity == "error"]
        head = f"{len(errors)} problem{'s' if len(errors) != 1 else ''} found"
        body = "\n".join(f"  {p}" for p in self.problems)
        super().__init__(root, f"{head}:\n{body}")


def raise_problems(problems: Iterable[Problem], root: str | os.PathLike[str] | None = None) -> None:
    """Raises :class:`DatasetError` when any problem is an error (warnings alone pass)."""
    found = list(problems)
    if any(p.severity == "error" for p in found):
        raise DatasetError(found, root)


class OutputError(Exception):
    """An output cannot be written as asked: its folder is not writable, it holds earlier
    results and ``overwrite`` was not given, or it is not an mvskit output (which
    ``overwrite`` never deletes). The message names the path and what to do.

    Attributes:
        path: the output path concerned.
    """

    def __init__(self, path: str | os.PathLike[str], reason: str) -> None:
        self.path = Path(path)
        self.reason = reason
        super().__init__(f"{path}: {reason}")


class OutputExistsError(OutputError, FileExistsError):
    """The output exists and replacing it was not asked for."""


def read_text_file(path: str | os.PathLike[str], what: str) -> str:
    """The UTF-8 text of a ``what`` file (a pair list, a camera, a scan list); a file that
    is not text is a :class:`DataError` naming the byte, not a ``UnicodeDecodeError``."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise DataError(
            path,
            f"not a text {what} file: byte {exc.object[exc.start]:#04x} at offset "
            f"{exc.start} is not UTF-8",
        ) from None
