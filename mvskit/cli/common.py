"""Helpers shared by the sub-commands."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
from collections.abc import Callable, Sequence
from typing import Any

import yaml

from mvskit.kernel.config import ConfigError
from mvskit.kernel.registry import RegistryError
from mvskit.network.checkpoint import CheckpointError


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
    except BrokenPipeError:
        # the reader went away (``mvskit components --json | head``): stop quietly, and keep
        # the interpreter from reporting the same error again when it flushes stdout at exit
        with contextlib.suppress(OSError, ValueError):
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        return 141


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


def add_dataset_arguments(p: argparse.ArgumentParser) -> None:
    """``--data``, ``--kind``, ``--num-views``, ``--scans``, ``--resize``, ``--option``: the
    dataset selection shared by the commands that read a dataset folder."""
    p.add_argument("--data", required=True, metavar="DIR", help="dataset folder")
    p.add_argument("--kind", default="auto", help="dataset layout (default: detect)")
    p.add_argument(
        "--num-views",
        type=int,
        help="views per sample, reference included (0: every listed source)",
    )
    p.add_argument("--scans", help="comma-separated scan names, or a list file")
    p.add_argument("--resize", help="resolution policy, e.g. official:864x1152 (docs/data.md)")
    p.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="any other dataset option (YAML value), e.g. interval_scale=1.06; repeatable",
    )


def add_checkpoint_run_arguments(p: argparse.ArgumentParser) -> None:
    """``CHECKPOINT``, the dataset selection (:func:`add_dataset_arguments`) and ``--out``:
    what every command that runs a checkpoint over a dataset folder reads."""
    p.add_argument("checkpoint", metavar="CHECKPOINT", help="mvskit checkpoint")
    add_dataset_arguments(p)
    p.add_argument("--out", required=True, metavar="OUT", help="output folder")


def dataset_options(args: argparse.Namespace) -> dict[str, Any]:
    """The ``build_dataset`` options of :func:`add_dataset_arguments`' arguments."""
    options: dict[str, Any] = {}
    for item in args.option:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise CLIError(f"--option {item!r}: expected KEY=VALUE")
        try:
            options[key.strip()] = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise CLIError(f"--option {item!r}: value is not valid YAML: {exc}") from None
    if args.num_views is not None:
        if args.num_views == 1 or args.num_views < 0:
            raise CLIError(
                f"--num-views {args.num_views}: expected 2 or more (the reference and at "
                f"least one source), or 0 for every listed source"
            )
        options["num_views"] = args.num_views or None
    if args.scans:
        options["scans"] = args.scans.split(",") if "," in args.scans else args.scans
    if args.resize:
        options["resize"] = args.resize
    return options


def scan_pairs(dataset: Any) -> dict[str, list]:
    """Each scan's pair-file entries, for the output's ``pair.txt``."""
    # lazy: a command imports its job's packages only when it runs (fast --help)
    from mvskit.io import read_pair

    pairs = {}
    for scan in getattr(dataset, "scans", []):
        try:
            pairs[scan] = read_pair(dataset.pair_file(scan))
        except (AttributeError, NotImplementedError, OSError, ValueError):
            continue
    return pairs


def size_type(minimum: int = 1) -> Callable[[str], tuple[int, int]]:
    """An argparse ``type`` parsing ``HxW`` into ``(H, W)``, each at least ``minimum``."""

    def parse(text: str) -> tuple[int, int]:
        try:
            h, w = (int(v) for v in text.lower().split("x"))
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected HxW such as 512x640, got {text!r}"
            ) from None
        if h < minimum or w < minimum:
            raise argparse.ArgumentTypeError(
                f"the size must be at least {minimum}x{minimum}, got {text!r}"
            )
        return h, w

    return parse
