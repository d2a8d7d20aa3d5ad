"""The one error path of the ``mvskit`` command line: exit codes and error messages.

Every command runs inside :func:`handle_errors`. An expected failure (bad data, config,
checkpoint or output folder, a missing file, Ctrl-C) ends with one message on stderr,
``mvskit COMMAND: error: <file or field>: <what is wrong> (<what was expected>)``, and the
exit code of its class in :class:`ExitCode` (the table is in ``docs/errors.md``). Anything
else is a bug: its traceback is printed, then a line that says so (exit 70).
``MVSKIT_DEBUG=1`` prints the full traceback of every failure.

Errors raised inside ``DataLoader`` worker processes reach the main process as a text
traceback (``Caught DataError in DataLoader worker process 0 ...``);
:func:`~mvskit.data.workers.unwrap_worker_error` recovers the original exception's class
and message from it, so ``--num-workers 2`` and ``--num-workers 0`` report the same line
with the same code.
"""

from __future__ import annotations

import errno
import os
import sys
import traceback
from enum import IntEnum
from types import TracebackType

from mvskit.data.workers import unwrap_worker_error
from mvskit.io.errors import DataError, OutputError
from mvskit.kernel.errors import ConfigError
from mvskit.kernel.registry import RegistryError
from mvskit.network.cascade import AssemblyError
from mvskit.network.checkpoint import CheckpointError


class ExitCode(IntEnum):
    """What ``mvskit``'s exit status means (``docs/errors.md`` has the same table)."""

    OK = 0
    #: the command ran and its check failed (``data check`` found errors, ``catalogue
    #: --check`` is out of date, a plugin failed to load)
    CHECK_FAILED = 1
    #: a bad command line, config file, ``--set`` override or component name
    USAGE = 2
    #: an input file is missing or malformed (dataset, depth map, point cloud, list)
    DATA = 3
    #: a checkpoint is missing, corrupt, not an mvskit checkpoint or does not fit
    CHECKPOINT = 4
    #: the output cannot be written: not writable, holds earlier results (no
    #: ``--overwrite``), or is not an mvskit output
    OUTPUT = 5
    #: a bug in mvskit or a plugin: the traceback is printed
    INTERNAL = 70
    #: interrupted by Ctrl-C (SIGINT)
    INTERRUPTED = 130
    #: the reader of stdout went away (``mvskit components --json | head``)
    BROKEN_PIPE = 141
    #: terminated by SIGTERM
    TERMINATED = 143


class CLIError(Exception):
    """A user-facing error of a command: printed without a traceback.

    Args:
        message: what is wrong and what was expected.
        code: the exit code (default :attr:`ExitCode.USAGE`).
    """

    def __init__(self, message: str, code: ExitCode = ExitCode.USAGE) -> None:
        super().__init__(message)
        self.code = code


class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that ``finally`` blocks and ``atexit``
    handlers (which remove temporary files) run as they do for Ctrl-C."""


#: Errno values of a failed write that are the output's fault, not a bug.
_OUTPUT_ERRNOS = frozenset(
    {errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT, errno.EEXIST}
)
_INPUT_ERRNOS = frozenset({errno.ENOENT, errno.ENOTDIR, errno.EISDIR})

#: Exception classes that are the user's to fix, by exit code (checked in order).
_CLASSES: tuple[tuple[tuple[type[BaseException], ...], ExitCode], ...] = (
    ((CheckpointError,), ExitCode.CHECKPOINT),
    ((OutputError,), ExitCode.OUTPUT),
    ((DataError,), ExitCode.DATA),
    ((ConfigError, RegistryError, AssemblyError), ExitCode.USAGE),
)


def _raised_by_mvskit(tb: TracebackType | None) -> bool:
    """Whether the innermost frame of ``tb`` is mvskit's (or a plugin's) own code: a
    ``ValueError`` mvskit raises checks an argument, one from inside torch is a bug."""
    last = None
    while tb is not None:
        last = tb
        tb = tb.tb_next
    if last is None:
        return False
    module = str(last.tb_frame.f_globals.get("__name__", ""))
    return module == "mvskit" or module.startswith(("mvskit.", "mvskit_"))


def classify(exc: BaseException) -> tuple[ExitCode, str] | None:
    """``(exit code, message)`` of an expected failure, ``None`` for a bug."""
    worker = unwrap_worker_error(exc)
    kind: type[BaseException] = type(exc) if worker is None else worker.type
    message = str(exc) if worker is None else worker.message
    if isinstance(exc, CLIError):
        return exc.code, message
    if issubclass(kind, CheckpointError):
        return ExitCode.CHECKPOINT, _short_checkpoint_message(message)
    if issubclass(kind, KeyboardInterrupt):
        return ExitCode.INTERRUPTED, "interrupted"
    for classes, code in _CLASSES:
        if issubclass(kind, classes):
            return code, message
    if issubclass(kind, OSError):
        return _os_error(exc if worker is None else None, kind, message)
    if issubclass(kind, ValueError) and (
        worker is not None or _raised_by_mvskit(exc.__traceback__)
    ):
        return ExitCode.USAGE, message
    return None


_WEIGHTS_ONLY = "Weights only load failed"


def _short_checkpoint_message(message: str) -> str:
    """torch's refusal of a ``weights_only`` load is a page of advice to load the file
    unsafely; one line says what it means for mvskit."""
    head, found, _ = message.partition(_WEIGHTS_ONLY)
    if not found:
        return message
    return (
        f"{head}it holds pickled objects other than tensors and plain data, or is corrupt "
        f"(mvskit never runs code from a checkpoint; convert official checkpoints with "
        f"`mvskit convert`)"
    )


def _os_error(
    exc: BaseException | None, kind: type[BaseException], message: str
) -> tuple[ExitCode, str] | None:
    number = getattr(exc, "errno", None)
    filename = getattr(exc, "filename", None)
    if exc is not None and filename is not None:
        message = f"{filename}: {os.strerror(number) if number else exc}"
    if issubclass(kind, PermissionError | FileExistsError) or number in _OUTPUT_ERRNOS:
        return ExitCode.OUTPUT, message
    if issubclass(kind, FileNotFoundError | NotADirectoryError | IsADirectoryError):
        return ExitCode.DATA, message
    if number in _INPUT_ERRNOS:
        return ExitCode.DATA, message
    return None


def debug() -> bool:
    """``MVSKIT_DEBUG`` set to anything but empty, ``0``, ``false`` or ``no``."""
    return os.environ.get("MVSKIT_DEBUG", "").strip().lower() not in ("", "0", "false", "no")


def report(command: str, exc: BaseException) -> int:
    """Prints what ``exc`` means for a user of ``mvskit COMMAND`` and returns the exit
    code (see the module docstring)."""
    found = classify(exc)
    if found is None or debug():
        traceback.print_exception(exc, file=sys.stderr)
    if found is None:
        print(
            f"mvskit {command}: internal error: {type(exc).__name__}: {exc}\n"
            f"This is a bug in mvskit (or a plugin), not a problem of your input; the "
            f"traceback above says where. Please report it with the command line.",
            file=sys.stderr,
        )
        return int(ExitCode.INTERNAL)
    code, message = found
    print(f"mvskit {command}: error: {message}", file=sys.stderr)
    return int(code)
