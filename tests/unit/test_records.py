"""Records: shape checks on construction and view selection."""

from __future__ import annotations

import pytest
import torch

from mvskit.testing.conformance import tiny_batch
from mvskit.utils.shapes import ShapeError


def test_select_views_keeps_the_reference() -> None:
    batch = tiny_batch(batch_size=1, num_views=4)
    sub = batch.select_views([0, 3, 1])
    assert sub.num_views == 3
    torch.testing.assert_close(sub.images[:, 1], batch.images[:, 3])
    torch.testing.assert_close(sub.cam_from_world[:, 2], batch.cam_from_world[:, 1])
    with pytest.raises(ValueError, match="must start with view 0"):
        batch.select_views([2, 0, 1])


def test_batch_shapes_are_checked_together() -> None:
    batch = tiny_batch(batch_size=2, num_views=3)
    with pytest.raises(ShapeError, match=r"MVSBatch.intrinsics: expected shape .* with V=3"):
        type(batch)(
            images=batch.images,
            intrinsics=batch.intrinsics[:, :2],
            cam_from_world=batch.cam_from_world,
            depth_range=batch.depth_range,
        )
