"""``mvskit plugins`` and ``mvskit components``."""

from __future__ import annotations

import argparse
import json

from mvskit.cli.common import add_command, add_switch, print_json, print_table
from mvskit.kernel.interfaces.component import ComponentKind
from mvskit.kernel.registry import get_registry


def plugins(args: argparse.Namespace) -> int:
    reg = get_registry()
    if args.json:
        print_json(
            [
                {
                    "name": p.name,
                    "entry_point": p.value,
                    "distribution": p.distribution,
                    "version": p.version,
                    "status": "loaded" if p.ok else "failed",
                    "error": p.error,
                }
                for p in reg.plugins + reg.disabled
            ]
        )
        return 0
    rows = []
    for p in reg.plugins:
        count = sum(1 for e in reg.components() if e.plugin is p)
        rows.append(
            (
                p.name,
                p.distribution,
                p.version,
                "loaded" if p.ok else "FAILED",
                count,
                p.value if p.ok else p.error,
            )
        )
    rows += [(p.name, p.distribution, p.version, "disabled", 0, p.value) for p in reg.disabled]
    print_table(
        rows, ("plugin", "distribution", "version", "status", "components", "entry point / error")
    )
    return 1 if reg.failed_plugins else 0


def _defaults(schema: dict) -> dict:
    """Setting name -> default value (``None`` where a setting has no default)."""
    props = schema.get("properties", {})
    return {k: v.get("default") for k, v in props.items() if k != "type"}


def components(args: argparse.Namespace) -> int:
    reg = get_registry()
    entries = reg.components(args.kind)
    if args.json or args.schema:
        rows = []
        for e in entries:
            schema = e.schema()
            row = {
                "name": e.name,
                "kind": e.kind.value,
                "distribution": e.plugin.distribution,
                "version": e.plugin.version,
                "summary": e.summary,
                "settings": _defaults(schema),
            }
            if args.schema:
                row["schema"] = schema
            rows.append(row)
        print_json(rows)
        return 0
    print_table(
        [
            (e.name, e.kind.value, e.plugin.distribution, e.plugin.version, e.summary)
            for e in entries
        ],
        ("name", "kind", "distribution", "version", "summary"),
    )
    if entries:
        print()
        for e in entries:
            settings = ", ".join(f"{k}={json.dumps(v)}" for k, v in _defaults(e.schema()).items())
            print(f"{e.name}: {settings or '(no settings)'}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = add_command(sub, "plugins", plugins, "list installed plugins with versions and status")
    add_switch(p, "--json", "machine-readable output")
    c = add_command(
        sub,
        "components",
        components,
        "list registered components with their distribution and config schema",
    )
    c.add_argument("--kind", choices=[k.value for k in ComponentKind], help="only this kind")
    add_switch(c, "--json", "machine-readable output (settings with defaults)")
    add_switch(c, "--schema", "JSON output including each full config JSON schema")
