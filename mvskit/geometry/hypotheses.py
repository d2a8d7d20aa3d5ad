"""Depth-hypothesis construction for cascade stages.

Inverse-depth sampling (the ICG-MVSNet / MVSTER / GeoMVSNet scheme):

- first stage: ``D`` planes uniform in inverse depth between ``1/far`` and ``1/near``,
  index 0 is the far end, so depth **decreases** along D;
- later stages: around the previous winner ``d*`` with the previous per-pixel inverse
  spacing ``Delta = 1/h[2] - 1/h[1]``, the bounds ``1/d* + r Delta`` and ``1/d* - r Delta``
  are sampled uniformly by ``D`` planes at the previous resolution, upsampled x2 in inverse
  depth (trilinear, ``align_corners=True``) and inverted. Nothing clamps the result to the
  depth range.

Linear sampling is the same construction in depth instead of inverse depth, with depth
**increasing** along D and refinements clamped to stay positive.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def _unit_steps(num: int, like: Tensor) -> Tensor:
    """``t_d = d / (D - 1)`` as :math:`(1, D, 1, 1)`."""
    if num < 2:
        raise ValueError(f"a depth sampler needs at least 2 hypotheses, got {num}")
    return torch.arange(num, device=like.device).to(like.dtype).view(1, num, 1, 1) / (num - 1)


def inverse_uniform(near: Tensor, far: Tensor, num: int, size: tuple[int, int]) -> Tensor:
    """:math:`(B, D, H, W)` planes uniform in inverse depth, far to near.

    Args:
        near, far: :math:`(B,)` depth bounds.
    """
    inv_near = 1.0 / near
    inv_far = 1.0 / far
    t = _unit_steps(num, near).repeat(near.shape[0], 1, size[0], size[1])
    inv = inv_far.view(-1, 1, 1, 1) + (inv_near - inv_far).view(-1, 1, 1, 1) * t
    return 1.0 / inv


def inverse_bounds(depth: Tensor, hypotheses: Tensor, ratio: float) -> tuple[Tensor, Tensor]:
    """Inverse-depth bounds ``(inv_min_depth, inv_max_depth)`` around ``depth``.

    Args:
        depth: :math:`(B, h, w)` chosen depth.
        hypotheses: :math:`(B, D, h, w)` the hypotheses it was chosen from (``D >= 3``).
        ratio: half-width in units of the inverse spacing between planes 1 and 2.

    Returns:
        Two :math:`(B, h, w)` tensors; the first is the larger inverse depth (near side).
    """
    if hypotheses.shape[1] < 3:
        raise ValueError(
            "inverse-depth refinement reads planes 1 and 2 of the previous "
            f"stage, which has only {hypotheses.shape[1]} hypotheses"
        )
    spacing = 1.0 / hypotheses[:, 2, :, :] - 1.0 / hypotheses[:, 1, :, :]
    inv_min_depth = 1.0 / depth + ratio * spacing
    inv_max_depth = 1.0 / depth - ratio * spacing
    return inv_min_depth, inv_max_depth


def inverse_refine(
    inv_min_depth: Tensor, inv_max_depth: Tensor, num: int, size: tuple[int, int]
) -> Tensor:
    """:math:`(B, D, H, W)` planes between two inverse bounds given at a coarser resolution,
    upsampled in inverse depth to ``size``."""
    B, h, w = inv_min_depth.shape
    t = _unit_steps(num, inv_min_depth).repeat(B, 1, h, w)
    inv = inv_max_depth.unsqueeze(1) + (inv_min_depth - inv_max_depth).unsqueeze(1) * t
    if (h, w) != tuple(size):
        inv = F.interpolate(
            inv.unsqueeze(1), [num, size[0], size[1]], mode="trilinear", align_corners=True
        ).squeeze(1)
    return 1.0 / inv


def linear_uniform(near: Tensor, far: Tensor, num: int, size: tuple[int, int]) -> Tensor:
    """:math:`(B, D, H, W)` planes uniform in depth, near to far."""
    t = _unit_steps(num, near).repeat(near.shape[0], 1, size[0], size[1])
    return near.view(-1, 1, 1, 1) + (far - near).view(-1, 1, 1, 1) * t


def linear_refine(
    depth: Tensor,
    hypotheses: Tensor,
    ratio: float,
    num: int,
    size: tuple[int, int],
    min_depth: float | Tensor,
) -> Tensor:
    """:math:`(B, D, H, W)` planes uniform in depth on ``depth +- ratio * spacing``.

    ``spacing`` is the previous per-pixel spacing ``h[1] - h[0]``; the window is shifted to
    stay above ``min_depth`` (a number, or per sample :math:`(B, 1, 1)`) and upsampled
    bilinearly (``align_corners=True``) to ``size``.
    """
    spacing = (hypotheses[:, 1] - hypotheses[:, 0]).abs()
    low = depth - ratio * spacing
    high = depth + ratio * spacing
    shift = (min_depth - low).clamp(min=0)
    low, high = low + shift, high + shift
    t = _unit_steps(num, depth)
    planes = low.unsqueeze(1) + (high - low).unsqueeze(1) * t
    if tuple(planes.shape[-2:]) != tuple(size):
        planes = F.interpolate(planes, size=list(size), mode="bilinear", align_corners=True)
    return planes
