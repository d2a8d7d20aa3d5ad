"""``mvskit catalogue [PATH] [--check]``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mvskit.cli.common import CLIError, add_switch, command
from mvskit.io.output import check_writable
from mvskit.kernel.registry.catalogue import catalogue_text, write_catalogue

HELP = "write (or check) the JSON catalogue of every registered component, preset and converter"


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("path", nargs="?", help="file to write (default: print)")
    add_switch(p, "--check", "only check PATH is current")


def catalogue(args: argparse.Namespace) -> int:
    if args.check and args.path is None:
        raise CLIError("--check needs the PATH of the catalogue to check")
    if args.path is None:
        sys.stdout.write(catalogue_text())
        return 0
    path = Path(args.path)
    if args.check:
        current = path.read_text(encoding="utf-8") if path.is_file() else ""
        if current != catalogue_text():
            print(f"{path} is out of date: run `mvskit catalogue {path}`", file=sys.stderr)
            return 1
        print(f"{path} is up to date")
        return 0
    check_writable(path, folder=False, flag="PATH")
    write_catalogue(path)
    print(f"wrote {path}")
    return 0


register = command("catalogue", catalogue, HELP, arguments=_arguments)
