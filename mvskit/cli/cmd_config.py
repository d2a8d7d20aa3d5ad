"""``mvskit config show|presets``."""

from __future__ import annotations

import argparse

from mvskit.cli.common import add_overrides, command, group, print_table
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


def _show_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", help="config file or preset name")
    add_overrides(p)


register = group(
    "config",
    "show resolved configs and list presets",
    command(
        "show",
        show,
        "print the resolved config (base chain, overrides and defaults applied)",
        arguments=_show_arguments,
    ),
    command("presets", presets, "list presets shipped by installed plugins"),
    description="Show a config resolved from a preset or file with --set overrides, "
    "or list the presets of the installed plugins.",
)
