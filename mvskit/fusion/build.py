"""Building a fuser from a name, a mapping or a config file."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, cast

import torch

from mvskit.kernel.config import ComponentChoice, ConfigError, apply_overrides, read_config_dict
from mvskit.kernel.interfaces.component import ComponentKind
from mvskit.kernel.interfaces.fuser import Fuser
from mvskit.kernel.registry import get_registry


def build_fuser(
    spec: str | Mapping[str, Any] | ComponentChoice | Path,
    overrides: Sequence[str] = (),
    device: torch.device | str | None = None,
) -> Fuser:
    """A registered fuser, validated by its own schema.

    Args:
        spec: a fuser name (``"mvskit.dynamic_dtu"``), a mapping with ``type`` and
            settings, a validated choice, or a YAML file (a whole config with a
            ``fusion:`` slot, or just the fuser mapping).
        overrides: ``key=value`` settings applied on top (YAML values), e.g. ``conf=0.5``.
        device: where the fuser computes (default CPU).

    >>> fuser = build_fuser("mvskit.dynamic_tnt", ["scene=Horse"])
    >>> fuser.config.start_level, fuser.config.conf
    (2, 0.2)
    """
    registry = get_registry()
    if isinstance(spec, ComponentChoice):
        raw: Any = spec.to_dict()
    elif isinstance(spec, Path) or (isinstance(spec, str) and spec.endswith((".yaml", ".yml"))):
        data = read_config_dict(Path(spec), registry=registry)
        raw = data.get("fusion", data)
        if not isinstance(raw, dict) or "type" not in raw:
            raise ConfigError(f"{spec}: no fuser found (expected a 'fusion:' mapping with a type)")
    elif isinstance(spec, str):
        raw = {"type": spec}
    else:
        raw = dict(spec)
    raw = apply_overrides(raw, overrides)
    choice = ComponentChoice.parse(raw, ComponentKind.FUSER, where="fusion", registry=registry)
    cls = cast("type[Fuser]", registry.get(ComponentKind.FUSER, choice.name).cls)
    return cls(choice.config(), device=device)
