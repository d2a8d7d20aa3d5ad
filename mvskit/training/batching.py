"""Splitting a batch into micro-batches (gradient accumulation)."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import torch
from torch import Tensor

from mvskit.kernel.records import MVSBatch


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


def concat_batches(batches: list[MVSBatch]) -> MVSBatch:
    """Concatenates batches along B (``meta``: per-sample lists are joined, tensors with a
    leading batch dimension concatenated, other values taken from the first batch)."""
    if not batches:
        raise ValueError("cannot collate an empty list of samples")
    first = batches[0]
    if len(batches) == 1:
        return first

    def cat(name: str) -> Tensor | None:
        values = [getattr(b, name) for b in batches]
        if all(v is None for v in values):
            return None
        if any(v is None for v in values):
            raise ValueError(f"cannot collate samples where only some have '{name}'")
        return torch.cat(values, dim=0)

    meta: dict[str, Any] = {}
    for key, value in first.meta.items():
        parts = [b.meta.get(key) for b in batches]
        lists = [p for p in parts if isinstance(p, list)]
        tensors = [p for p in parts if isinstance(p, Tensor) and p.ndim > 0]
        if isinstance(value, list) and len(lists) == len(parts):
            meta[key] = [x for p in lists for x in p]
        elif (
            isinstance(value, Tensor)
            and len(tensors) == len(parts)
            and all(p.shape[1:] == value.shape[1:] for p in tensors)
        ):
            meta[key] = torch.cat(tensors, dim=0)
        else:
            meta[key] = value
    return MVSBatch(
        images=cat("images"),  # type: ignore[arg-type]
        intrinsics=cat("intrinsics"),  # type: ignore[arg-type]
        cam_from_world=cat("cam_from_world"),  # type: ignore[arg-type]
        depth_range=cat("depth_range"),  # type: ignore[arg-type]
        depth=cat("depth"),
        mask=cat("mask"),
        meta=meta,
    )


def prepare_batch(batch: MVSBatch, device: torch.device | str) -> MVSBatch:
    """``batch`` on ``device`` with contiguous images: images stacked from HWC arrays keep
    a channels-last layout, which makes the convolutions and reductions of the networks
    much slower on CPU."""
    batch = batch.to(device)
    if not batch.images.is_contiguous():
        batch = replace(batch, images=batch.images.contiguous())
    return batch
