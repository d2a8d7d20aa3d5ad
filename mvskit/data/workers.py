"""Errors of ``DataLoader`` worker processes, as they would be without workers.

torch re-raises an exception of a worker process in the main process with the worker's
formatted traceback as the message (``Caught DataError in DataLoader worker process 0.
Original Traceback ...``), and as a ``RuntimeError`` where the class cannot be rebuilt
from one string (every :class:`~mvskit.io.errors.DataError`). :func:`unwrap_worker_error`
recovers the original class and message from that text; :func:`unwrap_failures` wraps the
iteration over a loader so that the main process raises the original error again: a
missing image reads ``images/00000003.png: image not found ...`` with ``--num-workers 2``
exactly as with ``--num-workers 0``.
"""

from __future__ import annotations

import builtins
import importlib
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import TypeVar

from mvskit.io.errors import DataError

T = TypeVar("T")

_WORKER_HEAD = re.compile(r"^Caught (\w+) in DataLoader worker process \d+\.\n")


@dataclass(frozen=True)
class WorkerError:
    """An exception that a ``DataLoader`` worker raised: its class and message."""

    type: type[BaseException]
    message: str

    def rebuild(self) -> BaseException:
        """The exception as the worker raised it (same class and message; a
        :class:`DataError` loses its ``path`` and ``line`` attributes, not its text)."""
        if issubclass(self.type, DataError):
            try:  # the layout of DataError and MissingFileError: (path, reason)
                return self.type(None, self.message)
            except TypeError:
                return DataError(None, self.message)
        try:
            return self.type(self.message)
        except Exception:
            return RuntimeError(self.message)


def unwrap_worker_error(exc: BaseException) -> WorkerError | None:
    """The original exception of a ``DataLoader`` worker's re-raised error, else ``None``.

    The last exception block of the worker's traceback text is ``module.Class: message``;
    the class is looked up again (mvskit's, its plugins' and builtin exceptions only,
    else ``RuntimeError``).
    """
    text = str(exc)
    given = getattr(exc, "given", None)  # a DataError torch rebuilt from the text alone
    if isinstance(exc, DataError) and isinstance(given, str) and _WORKER_HEAD.match(given):
        text = given
    if not _WORKER_HEAD.match(text):
        return None
    body = text.split("Traceback (most recent call last):\n")[-1]
    lines = body.splitlines()
    start = next((i for i, line in enumerate(lines) if line and not line[0].isspace()), None)
    if start is None:
        return None
    name, sep, first = lines[start].partition(": ")
    message = "\n".join([first, *lines[start + 1 :]]).rstrip() if sep else ""
    return WorkerError(_exception_class(name), message)


def _exception_class(qualified: str) -> type[BaseException]:
    module, _, name = qualified.rpartition(".")
    found: object = None
    if not module:
        found = getattr(builtins, name, None)
    elif module == "mvskit" or module.startswith(("mvskit.", "mvskit_")):
        try:
            found = getattr(importlib.import_module(module), name, None)
        except ImportError:
            found = None
    if isinstance(found, type) and issubclass(found, BaseException):
        return found
    return RuntimeError


def unwrap_failures(items: Iterable[T]) -> Iterator[T]:
    """Yields ``items`` (e.g. a ``DataLoader``); a worker's error is raised again as the
    original exception (:meth:`WorkerError.rebuild`)."""
    iterator = iter(items)
    while True:
        try:
            item = next(iterator)
        except StopIteration:
            return
        except Exception as exc:
            worker = unwrap_worker_error(exc)
            if worker is None:
                raise
            raise worker.rebuild() from None
        yield item
