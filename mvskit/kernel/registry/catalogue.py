"""The catalogue of registered components, presets and checkpoint converters.

The repository keeps a generated copy in ``registry/catalogue.json``; a test checks it
is current (refresh it with ``mvskit catalogue registry/catalogue.json``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mvskit.kernel.interfaces.component import ComponentKind
from mvskit.kernel.registry import Registry, get_registry
from mvskit.kernel.slots import TOP_LEVEL, slot_of
from mvskit.utils.atomic import atomic_write_text


def build_catalogue(registry: Registry | None = None) -> dict[str, Any]:
    """Every component (name, kind, the config key it goes under, distribution, summary,
    config JSON Schema), preset, comparison spec, dataset kind and converter, in a stable
    order (no versions, so releases do not churn it)."""
    registry = registry or get_registry()
    return {
        "components": [
            {
                "name": e.name,
                "kind": e.kind.value,
                "config_key": config_key(e.kind),
                "distribution": e.plugin.distribution,
                "summary": e.summary,
                "config_schema": e.schema(),
            }
            for e in registry.components()
        ],
        "presets": [
            {"name": name, "distribution": plugin.distribution}
            for name, (_path, plugin) in sorted(registry.presets().items())
        ],
        "comparisons": [
            {"name": name, "distribution": plugin.distribution}
            for name, (_path, plugin) in sorted(registry.comparisons().items())
        ],
        "datasets": [
            {"kind": kind, "distribution": e.plugin.distribution, "options": e.options()}
            for kind, e in registry.datasets().items()
        ],
        "converters": [
            {"name": c.name, "distribution": c.plugin.distribution, "source": c.description}
            for c in registry.converters()
        ],
    }


def config_key(kind: ComponentKind) -> str:
    """Where components of ``kind`` are chosen in a config, e.g. ``model.aggregator``."""
    found = slot_of(kind)
    if found is not None:
        return found.where
    return next(key for key, k in TOP_LEVEL.items() if k == kind)


def catalogue_text(registry: Registry | None = None) -> str:
    return json.dumps(build_catalogue(registry), indent=2, sort_keys=False) + "\n"


def write_catalogue(path: str | Path, registry: Registry | None = None) -> Path:
    atomic_write_text(path, catalogue_text(registry))
    return Path(path)
