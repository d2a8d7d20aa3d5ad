"""What the ray-cast warping oracles (``tests/unit/test_warping_oracle.py``, the plane;
``tests/oracles/test_sphere_oracle.py``, the sphere) share: the tiny float64 network, the
batch of a rig, and the warp of every stage's rendered sources onto the reference at the
rendered reference depth through the network's own stage context."""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import numpy as np
import torch

from mvskit.geometry import plane_sweep
from mvskit.kernel.records import MVSBatch
from mvskit.network import CascadeMVSNet
from mvskit.testing.conformance import tiny_network

#: ``render(b, stride, (h, w))``: sample ``b``'s images :math:`(V, 3, h, w)` at a stage of
#: ``stride``, its reference z-depth :math:`(h, w)` and where each source's warp is scored
#: :math:`(S, h, w)`
Render = Callable[[int, int, tuple[int, int]], tuple[np.ndarray, np.ndarray, np.ndarray]]


@functools.cache
def oracle_network() -> CascadeMVSNet:
    return tiny_network("mvskit.fpn", dtype=torch.float64)


def stage_warp_errors(
    rig: dict, intrinsics: torch.Tensor, size: tuple[int, int], render: Render
) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Per stride of :func:`oracle_network`: the largest error over the channels of each
    source warped at the reference depth :math:`(B, S, h, w)`, and where it is scored.

    ``rig``: :func:`mvskit.testing.strategies.batched_rigs` (its ``cam_from_world`` and
    ``depth_range``); ``intrinsics`` :math:`(B, V, 3, 3)` at full size ``(H, W)``.
    """
    net = oracle_network()
    H, W = size
    B, V = intrinsics.shape[:2]
    batch = MVSBatch(
        images=torch.zeros(B, V, 3, H, W, dtype=torch.float64),
        intrinsics=intrinsics,
        cam_from_world=rig["cam_from_world"],
        depth_range=rig["depth_range"],
    )
    out = {}
    for stage, stride in enumerate(net.strides):
        ctx = net.stage_context(stage, batch, None)
        shape = (math.ceil(H / stride), math.ceil(W / stride))
        images = np.zeros((B, V, 3, *shape))
        ref_depth = np.zeros((B, 1, *shape))
        valid = np.zeros((B, V - 1, *shape), dtype=bool)
        for b in range(B):
            images[b], ref_depth[b, 0], valid[b] = render(b, stride, shape)
        warped = plane_sweep(
            torch.from_numpy(images[:, 1:]), ctx.proj_src_from_ref, torch.from_numpy(ref_depth)
        )[:, :, :, 0].numpy()
        out[stride] = (np.abs(warped - images[:, :1]).max(axis=2), valid)
    return out
