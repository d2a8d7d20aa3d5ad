"""What the official-checkpoint converters share: reading widths off an official state
dict and building the converted checkpoint on a preset."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from mvskit.kernel.config import dump_config, load_config
from mvskit.network.checkpoint import CheckpointError, ConvertedCheckpoint, KeyMap


def weight_shape(state: Mapping[str, Any], key: str, model: str) -> tuple[int, ...]:
    """Shape of ``key`` (with or without a ``module.`` prefix)."""
    for name in (key, f"module.{key}"):
        if name in state:
            return tuple(state[name].shape)
    raise CheckpointError(f"not a complete {model} checkpoint: it has no {key!r} weight")


def stage_indices(names: Iterable[str], prefix: str, model: str, stages: int = 4) -> list[int]:
    """The stage indices ``i`` of keys ``<prefix>.<i>.*``; they must be ``0 .. stages-1``."""
    found = sorted({int(k.split(".")[1]) for k in names if k.startswith(prefix + ".")})
    if found != list(range(stages)):
        raise CheckpointError(
            f"the {model} checkpoint has regularizers for stages {found} ({prefix}.<i>); "
            f"the mvskit network has {stages} stages ({prefix}.0 .. {prefix}.{stages - 1})"
        )
    return found


def converted(
    checkpoint: Any,
    state: Mapping[str, Any],
    key_map: KeyMap,
    preset: str,
    overrides: list[str],
) -> ConvertedCheckpoint:
    """The mapped state dict on ``preset`` with ``overrides`` (the official epoch, when the
    container has one, goes to the checkpoint's meta)."""
    config = load_config(preset, overrides)
    mapped, notices = key_map.apply(state)
    meta: dict[str, Any] = {}
    if isinstance(checkpoint, dict) and "epoch" in checkpoint:
        meta["official_epoch"] = int(checkpoint["epoch"])
    return ConvertedCheckpoint(
        config=dump_config(config), state_dict=mapped, notices=notices, meta=meta
    )
