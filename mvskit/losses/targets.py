"""Ground truth at the resolution of each cascade stage.

Convention: a stage map of stride ``s`` samples image pixel ``s i`` at its index ``i``
(pixel centres, see ``docs/conventions.md``), so its ground truth is the full-resolution
map taken at every ``s``-th pixel, ``depth[:, ::s, ::s]`` (nearest neighbour, no
averaging), as the official cascade training loaders build their per-stage pyramids.
"""

from __future__ import annotations

from dataclasses import dataclass

from torch import Tensor

from mvskit.kernel.records import MVSBatch, StageOutput


@dataclass(frozen=True)
class StageTarget:
    """Ground truth of one stage.

    Attributes:
        depth: :math:`(B, h, w)` z-depth.
        mask: :math:`(B, h, w)` boolean validity.
        stride: the stage's stride relative to the image.
    """

    depth: Tensor
    mask: Tensor
    stride: int


def stage_stride(image_size: tuple[int, int], stage_size: tuple[int, int]) -> int:
    """The stride of a stage map of ``stage_size`` computed from an image of ``image_size``.

    A stride-``s`` map of an ``H x W`` image is ``ceil(H / s) x ceil(W / s)``. Where several
    integers fit (tiny maps), the power of two is taken, the cascade networks' strides.
    """
    H, W = image_size
    h, w = stage_size
    fits = [s for s in range(1, max(H, W) + 1) if -(-H // s) == h and -(-W // s) == w]
    if not fits:
        raise ValueError(
            f"a stage map of {h}x{w} is not a strided sampling of a {H}x{W} image "
            f"(expected ceil(H/s) x ceil(W/s) for an integer stride s)"
        )
    powers = [s for s in fits if s & (s - 1) == 0]
    return (powers or fits)[0]


def stage_target(batch: MVSBatch, stage: StageOutput) -> StageTarget:
    """The batch's ground truth sampled at ``stage``'s pixels.

    Raises:
        ValueError: the batch has no ``depth`` (training needs ground truth).
    """
    if batch.depth is None:
        raise ValueError("the batch has no ground-truth depth, which the loss needs")
    stride = stage_stride(batch.image_size, stage.size)
    depth = batch.depth[:, ::stride, ::stride]
    mask = depth > 0 if batch.mask is None else batch.mask[:, ::stride, ::stride].bool()
    return StageTarget(depth=depth, mask=mask, stride=stride)
