"""``mvskit convert --from FORMAT IN OUT``."""

from __future__ import annotations

import argparse

from mvskit.cli.common import CLIError, add_overrides, add_switch, command, output_file, print_table
from mvskit.kernel.registry import get_registry
from mvskit.network.checkpoint import convert_checkpoint

HELP = (
    "convert an official checkpoint into an mvskit checkpoint (weights, resolved config "
    "and a model card; OUT.safetensors writes the safetensors format)"
)


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--from", dest="fmt", metavar="FORMAT", help="source format, e.g. icg-official")
    p.add_argument("--config", help="config (preset or file) instead of the format's default")
    p.add_argument(
        "--trained-on",
        metavar="TEXT",
        help="what the official weights were trained on, for the model card (e.g. 'DTU "
        "training set, official release'); official containers do not record it",
    )
    add_switch(p, "--list", "list known formats")
    add_overrides(p)
    p.add_argument("input", nargs="?", metavar="IN")
    p.add_argument("output", nargs="?", metavar="OUT", type=output_file("OUT"))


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
        args.fmt,
        args.input,
        args.output,
        config=args.config,
        overrides=args.overrides,
        trained_on=args.trained_on,
    )
    for notice in notices:
        print(f"notice: {notice}")
    print(f"wrote {out}")
    return 0


register = command("convert", convert, HELP, arguments=_arguments)
