"""Shared helpers of the baseline plugin's tests: tiny batches with a known scene."""

from __future__ import annotations

from dataclasses import replace

import torch

from mvskit import MVSBatch
from mvskit.testing.conformance import tiny_batch


def plane_batch(
    batch_size: int = 2,
    num_views: int = 3,
    dtype: torch.dtype = torch.float32,
    depth: float = 600.0,
) -> MVSBatch:
    """:func:`mvskit.testing.conformance.tiny_batch` (64x64, sources orbiting a point 600
    ahead) with ground truth of a fronto-parallel plane at ``depth``, valid on the left
    three quarters."""
    batch = tiny_batch(batch_size, num_views, dtype)
    B, H, W = batch.batch_size, *batch.image_size
    gt = torch.full((B, H, W), depth, dtype=dtype)
    mask = torch.zeros(B, H, W, dtype=torch.bool)
    mask[..., : 3 * W // 4] = True
    return replace(batch, depth=gt, mask=mask)
