"""The ``mvskit`` command line.

Every module ``mvskit/cli/cmd_<name>.py`` defines ``register(subparsers)``, which adds its
sub-command; :func:`main` discovers them, so a new command is one new file. Every failure
goes through one error path (:mod:`mvskit.cli.errors`): one message and a documented exit
code (``docs/errors.md``), a traceback only for a bug (or with ``MVSKIT_DEBUG=1``).

Importing this package turns on torch's huge-page allocations for large CPU tensors
(:mod:`mvskit.utils.hugepages`) unless ``THP_MEM_ALLOC_ENABLE`` is set already; it must
happen before torch is imported, so it comes before every other import.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence

from mvskit.utils import hugepages

hugepages.enable()

from mvskit.cli.common import run_command  # noqa: E402  (after the allocator setting)
from mvskit.cli.errors import CLIError, ExitCode, report  # noqa: E402


def build_parser() -> argparse.ArgumentParser:
    # lazy: a command imports its job's packages only when it runs (fast --help)
    from mvskit import __version__

    parser = argparse.ArgumentParser(
        prog="mvskit",
        description="Modular cascade multi-view stereo: build, train, run, "
        "fuse and evaluate networks assembled from plugin components.",
    )
    parser.add_argument("--version", action="version", version=f"mvskit {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    package = importlib.import_module(__name__)
    for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda m: m.name):
        if info.name.startswith("cmd_"):
            module = importlib.import_module(f"{__name__}.{info.name}")
            module.register(sub)
    return parser


def _command(argv: Sequence[str] | None) -> str:
    words = list(sys.argv[1:] if argv is None else argv)
    return next((w for w in words if not w.startswith("-")), "")


def main(argv: Sequence[str] | None = None) -> int:
    """Parses ``argv`` and runs the command; returns the exit code (:class:`ExitCode`)."""
    try:
        parser = build_parser()
        # argument types check what they can before any work (an output folder that
        # cannot be written is refused here)
        args = parser.parse_args(argv)
    except SystemExit:
        raise
    except (Exception, KeyboardInterrupt) as exc:
        return report(_command(argv), exc)
    return run_command(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

__all__ = ["CLIError", "ExitCode", "build_parser", "main"]
