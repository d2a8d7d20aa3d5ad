"""What the official-checkpoint converters of the baselines share: reading widths and
stage indices off an official state dict (the converted checkpoint itself is built by
:func:`mvskit.network.converted_checkpoint`)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from mvskit.network import CheckpointError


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
