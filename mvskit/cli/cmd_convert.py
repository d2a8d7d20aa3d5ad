"""``mvskit convert --from FORMAT IN OUT``."""

from __future__ import annotations

import argparse

from mvskit.cli.common import CLIError, add_command, add_overrides, print_table
from mvskit.kernel.registry import get_registry
from mvskit.network.checkpoint import convert_checkpoint


def convert(args: argparse.Namespace) -> int:
    if args.list:
        print_table(
            [(c.name, c.plugin.distribution, c.description) for c in get_registry().converters()],
            ("format", "distribution", "source"),
        )
        return 0
    if not (args.fmt and args.input and args.output):
        raise CLIError("need --from FORMAT, IN and OUT (see --list for formats)")
    out, notices = convert_checkpoint(
        args.fmt, args.input, args.output, config=args.config, overrides=args.overrides
    )
    for notice in notices:
        print(f"notice: {notice}")
    print(f"wrote {out}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "convert",
        convert,
        "convert an official checkpoint into an mvskit checkpoint (weights plus resolved config)",
    )
    p.add_argument("--from", dest="fmt", metavar="FORMAT", help="source format, e.g. icg-official")
    p.add_argument("--config", help="config (preset or file) instead of the format's default")
    p.add_argument("--list", action="store_true", help="list known formats")
    add_overrides(p)
    p.add_argument("input", nargs="?", metavar="IN")
    p.add_argument("output", nargs="?", metavar="OUT")
