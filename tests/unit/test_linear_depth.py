"""``mvskit.linear_depth``: refinement windows stay above each sample's own floor."""

from __future__ import annotations

import torch

from mvskit.components import LinearDepthSampler
from mvskit.kernel.records import StageContext, StageOutput, StageSpec


def _context(near: list[float]) -> StageContext:
    B, h, w = len(near), 2, 2
    depth_range = torch.tensor([[n, 2 * n + 500] for n in near])
    hyp = torch.tensor([400.0, 500.0, 600.0, 700.0]).view(1, 4, 1, 1).expand(B, 4, h, w)
    previous = StageOutput(
        depth=torch.full((B, h, w), 410.0),
        confidence=torch.ones(B, h, w),
        prob=torch.full((B, 4, h, w), 0.25),
        hypotheses=hyp.clone(),
    )
    return StageContext(
        index=1,
        stride=1,
        intrinsics=torch.eye(3).expand(B, 2, 3, 3),
        cam_from_world=torch.eye(4).expand(B, 2, 4, 4),
        depth_range=depth_range,
        images=torch.zeros(B, 2, 3, h, w),
        size=(h, w),
        previous=previous,
    )


def test_refinement_floor_is_per_sample() -> None:
    spec = StageSpec(index=1, num_stages=2, stride=1, feature_channels=8)
    config = LinearDepthSampler.Config(num_hypotheses=4, interval_ratio=3.0)
    sampler = LinearDepthSampler(config, spec)
    alone = sampler(_context([400.0]))
    batched = sampler(_context([400.0, 100.0]))
    # 410 - 3 * 100 = 110 lies below sample 0's floor 0.5 * 400: the window is shifted up,
    # whatever the other sample's near bound
    assert alone.min().item() == 200.0
    torch.testing.assert_close(batched[:1], alone)
    assert batched[1].min().item() == 110.0
