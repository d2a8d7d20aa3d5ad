"""``mvskit config show|presets``."""

from __future__ import annotations

import argparse

from mvskit.cli.common import add_command, add_overrides, print_table
from mvskit.kernel.config import config_to_yaml, load_config
from mvskit.kernel.registry import get_registry


def show(args: argparse.Namespace) -> int:
    config = load_config(args.config, args.overrides)
    print(config_to_yaml(config), end="")
    return 0


def presets(args: argparse.Namespace) -> int:
    rows = [
        (name, plugin.distribution, str(path))
        for name, (path, plugin) in sorted(get_registry().presets().items())
    ]
    print_table(rows, ("preset", "distribution", "file"))
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "config",
        help="show resolved configs and list presets",
        description="Show a config resolved from a preset or file with --set overrides, "
        "or list the presets of the installed plugins.",
    )
    actions = parser.add_subparsers(dest="action", metavar="ACTION")
    actions.required = True
    s = add_command(
        actions,
        "show",
        show,
        "print the resolved config (base chain, overrides and defaults applied)",
    )
    s.add_argument("config", help="config file or preset name")
    add_overrides(s)
    add_command(actions, "presets", presets, "list presets shipped by installed plugins")
