"""Reading, merging, overriding and writing configs.

- YAML is data only (``yaml.safe_load``).
- A file may name one ``base:``: a preset name or a path relative to the file. The file's
  mappings are merged into the base recursively; lists and scalars replace; a mapping whose
  ``type`` differs from the base's replaces that subtree instead of merging into it.
- Overrides ``dotted.key=value`` (values parsed as YAML) apply after the merge, with the
  same rule for ``type``.
- :func:`dump_config` writes the resolved config (defaults filled in); loading it again
  gives an equal :class:`~mvskit.kernel.config.schema.Config`.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from importlib.abc import Traversable
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from mvskit.kernel.config.choice import _format_validation
from mvskit.kernel.config.schema import Config, ModelConfig
from mvskit.kernel.errors import ConfigError
from mvskit.kernel.registry import Registry, UnknownComponentError, get_registry

Source = str | Path | Traversable


def merge(base: dict[str, Any], child: dict[str, Any]) -> dict[str, Any]:
    """Recursive merge of ``child`` into ``base`` (neither is modified)."""
    out = copy.deepcopy(base)
    for key, value in child.items():
        old = out.get(key)
        if isinstance(old, dict) and isinstance(value, dict):
            if "type" in value and value.get("type") != old.get("type"):
                out[key] = copy.deepcopy(value)
            else:
                out[key] = merge(old, value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _read_yaml(source: Path | Traversable, what: str) -> dict[str, Any]:
    try:
        text = source.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{what}: cannot read config {source}: {exc}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{source}: not valid YAML: {exc}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(
            f"{source}: a config must be a mapping at the top level, got {type(data).__name__}"
        )
    return data


def _locate(ref: Source, relative_to: Path | None, registry: Registry) -> Path | Traversable:
    if not isinstance(ref, str):
        return ref
    candidates = []
    if relative_to is not None:
        candidates.append(relative_to / ref)
    candidates.append(Path(ref))
    for path in candidates:
        if path.is_file():
            return path
    missing = f"config file {ref!r} does not exist (looked for {', '.join(map(str, candidates))})"
    if any(c in ref for c in "/\\"):  # a path, never a preset: do not fall back to one
        raise ConfigError(missing)
    looks_like_file = ref.endswith((".yaml", ".yml"))
    try:
        return registry.preset(Path(ref).stem if looks_like_file else ref)
    except UnknownComponentError as exc:
        if looks_like_file:
            raise ConfigError(missing) from None
        raise ConfigError(f"{ref!r} is neither a config file nor a preset: {exc}") from None


def read_config_dict(source: Source, *, registry: Registry | None = None) -> dict[str, Any]:
    """The merged raw mapping of a config file or preset, with its ``base:`` chain applied."""
    registry = registry or get_registry()
    chain: list[str] = []
    current: Source = source
    relative_to: Path | None = None
    layers: list[dict[str, Any]] = []
    while True:
        located = _locate(current, relative_to, registry)
        key = str(located)
        if key in chain:
            raise ConfigError("config base chain forms a cycle: " + " -> ".join([*chain, key]))
        chain.append(key)
        data = _read_yaml(located, "base" if layers else "config")
        base = data.pop("base", None)
        layers.append(data)
        if base is None:
            break
        if not isinstance(base, str):
            raise ConfigError(
                f"{located}: 'base' must be one preset name or relative path, got {base!r}"
            )
        current = base
        relative_to = located.parent if isinstance(located, Path) else None
    merged: dict[str, Any] = {}
    for layer in reversed(layers):
        merged = merge(merged, layer)
    return merged


def apply_overrides(data: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """Applies ``dotted.key=value`` overrides (YAML values) to a raw config mapping."""
    out = copy.deepcopy(data)
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r}: expected dotted.key=value")
        path, _, text = item.partition("=")
        keys = [k for k in path.strip().split(".") if k]
        if not keys:
            raise ConfigError(f"override {item!r}: empty key")
        try:
            value = yaml.safe_load(text) if text.strip() else None
        except yaml.YAMLError as exc:
            raise ConfigError(f"override {item!r}: value is not valid YAML: {exc}") from None
        node = out
        for depth, key in enumerate(keys[:-1]):
            child = node.get(key)
            if child is None:
                child = node[key] = {}
            if not isinstance(child, dict):
                raise ConfigError(
                    f"override {item!r}: {'.'.join(keys[: depth + 1])} is a "
                    f"{type(child).__name__}, not a mapping"
                )
            node = child
        last = keys[-1]
        if last == "type" and node.get("type") not in (None, value):
            node.clear()
        # through merge, so a mapping value with another ``type`` replaces the subtree
        node[last] = merge({last: node.get(last)}, {last: value})[last]
    return out


def config_from_dict(data: dict[str, Any], *, registry: Registry | None = None) -> Config:
    """Validates a raw mapping into a :class:`Config`."""
    registry = registry or get_registry()
    try:
        return Config.model_validate(data, context={"registry": registry})
    except ValidationError as exc:
        raise ConfigError(f"invalid config: {_format_validation(exc, Config)}") from None


def load_config(
    source: Source | dict[str, Any] | Config | ModelConfig,
    overrides: Sequence[str] = (),
    *,
    registry: Registry | None = None,
) -> Config:
    """Loads a config file, preset name, raw mapping or config object, applying
    ``overrides``."""
    registry = registry or get_registry()
    if isinstance(source, ModelConfig):
        source = Config(model=source)
    if isinstance(source, Config):
        source = dump_config(source)
    if isinstance(source, dict):
        data = copy.deepcopy(source)
        base = data.pop("base", None)
        if base is not None:
            data = merge(read_config_dict(base, registry=registry), data)
    else:
        data = read_config_dict(source, registry=registry)
    return config_from_dict(apply_overrides(data, overrides), registry=registry)


def dump_config(config: Config) -> dict[str, Any]:
    """The resolved config as plain data (every default filled in)."""
    return config.model_dump(mode="json")


def config_to_yaml(config: Config) -> str:
    return yaml.safe_dump(dump_config(config), sort_keys=False, default_flow_style=None)


def config_differences(a: Any, b: Any, prefix: str = "") -> list[str]:
    """Dotted keys at which two dumped configs (nested dicts) differ: ``a``'s keys in order,
    then the keys only ``b`` has. A list or scalar that differs is one key."""
    if isinstance(a, dict) and isinstance(b, dict):
        out: list[str] = []
        for key in list(a) + [k for k in b if k not in a]:
            out += config_differences(a.get(key), b.get(key), f"{prefix}{key}.")
        return out
    return [] if a == b else [prefix.rstrip(".")]
