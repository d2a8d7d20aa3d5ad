"""Helpers shared by the sub-commands."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from typing import Any

from mvskit.checkpoint import CheckpointError
from mvskit.config import ConfigError
from mvskit.registry import RegistryError


class CLIError(Exception):
    """A user-facing error: printed without a traceback, exit status 2."""


#: Exceptions whose message is the whole story for a user.
USER_ERRORS: tuple[type[BaseException], ...] = (
    CLIError,
    ConfigError,
    CheckpointError,
    RegistryError,
    FileNotFoundError,
    NotADirectoryError,
    ValueError,
)


def run_command(args: argparse.Namespace) -> int:
    handler: Callable[[argparse.Namespace], int | None] = args.handler
    try:
        return int(handler(args) or 0)
    except USER_ERRORS as exc:
        print(f"mvskit {args.command}: error: {exc}", file=sys.stderr)
        return 2


def add_command(
    sub: Any,
    name: str,
    handler: Callable[[argparse.Namespace], int | None],
    help: str,
    description: str | None = None,
) -> argparse.ArgumentParser:
    parser = sub.add_parser(name, help=help, description=description or help)
    parser.set_defaults(handler=handler)
    return parser


def add_overrides(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config value (dotted key, YAML value); repeatable",
    )


def print_table(rows: Sequence[Sequence[Any]], header: Sequence[str]) -> None:
    cells = [[str(c) for c in header]] + [[str(c) for c in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    for n, row in enumerate(cells):
        print("  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip())
        if n == 0:
            print("  ".join("-" * w for w in widths))


def print_json(data: Any) -> None:
    print(json.dumps(data, indent=2, sort_keys=False))
