"""Splitting a batch into micro-batches (gradient accumulation)."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from torch import Tensor

from mvskit.records import MVSBatch


def _slice_meta(value: Any, size: int, start: int, stop: int) -> Any:
    if isinstance(value, Tensor) and value.ndim > 0 and value.shape[0] == size:
        return value[start:stop]
    if isinstance(value, list | tuple) and len(value) == size:
        return type(value)(value[start:stop])
    return value


def slice_batch(batch: MVSBatch, start: int, stop: int) -> MVSBatch:
    """Samples ``start:stop`` of ``batch``; per-sample ``meta`` entries (tensors and
    sequences of length B) are sliced too, others are kept."""
    B = batch.batch_size
    return replace(
        batch,
        images=batch.images[start:stop],
        intrinsics=batch.intrinsics[start:stop],
        cam_from_world=batch.cam_from_world[start:stop],
        depth_range=batch.depth_range[start:stop],
        depth=None if batch.depth is None else batch.depth[start:stop],
        mask=None if batch.mask is None else batch.mask[start:stop],
        meta={k: _slice_meta(v, B, start, stop) for k, v in batch.meta.items()},
    )


def split_batch(batch: MVSBatch, size: int) -> list[MVSBatch]:
    """Consecutive micro-batches of ``size`` samples (the last may be smaller)."""
    B = batch.batch_size
    if size >= B:
        return [batch]
    return [slice_batch(batch, i, min(i + size, B)) for i in range(0, B, size)]
