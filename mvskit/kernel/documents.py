"""Reading a YAML or JSON document that must be a mapping, with errors that name the file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal, Protocol

import yaml

from mvskit.kernel.errors import ConfigError


class _Readable(Protocol):
    def read_text(self, encoding: str = ...) -> str: ...


def read_mapping(
    source: Path | _Readable, what: str, fmt: Literal["yaml", "json"] = "yaml"
) -> dict[str, Any]:
    """The mapping stored in ``source`` (a path or an ``importlib.resources`` file).

    Args:
        what: what the document is, for messages ("comparison spec", ...).
        fmt: ``"yaml"`` (data only: ``yaml.safe_load``; an empty file is ``{}``) or
            ``"json"``.

    Raises:
        ConfigError: the file cannot be read, does not parse, or is not a mapping; the
            message names the file.
    """
    try:
        text = source.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read {what} {source}: {exc}") from None
    try:
        data = json.loads(text) if fmt == "json" else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as exc:
        raise ConfigError(f"{source}: not valid {fmt.upper()}: {exc}") from None
    if data is None and fmt == "yaml":
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: a {what} must be a mapping, got {type(data).__name__}")
    return data
