"""``icg.cross_entropy`` on hand-made stage outputs, and per-stage ground truth."""

from __future__ import annotations

import math

import pytest
import torch

from mvskit.kernel.records import MVSBatch, MVSOutput, StageOutput
from mvskit.kernel.registry import get_registry
from mvskit.losses.targets import stage_stride, stage_target


def _loss(**config):
    entry = get_registry().get("loss", "icg.cross_entropy")
    return entry.cls(entry.cls.Config(**config), config.pop("_stages", 1))


def _batch(depth: torch.Tensor, mask: torch.Tensor | None = None) -> MVSBatch:
    B, H, W = depth.shape
    return MVSBatch(
        images=torch.zeros(B, 2, 3, H, W),
        intrinsics=torch.eye(3).expand(B, 2, 3, 3),
        cam_from_world=torch.eye(4).expand(B, 2, 4, 4),
        depth_range=torch.tensor([[1.0, 10.0]]).expand(B, 2),
        depth=depth,
        mask=mask,
    )


def _stage(prob: torch.Tensor, hyp: torch.Tensor) -> StageOutput:
    conf, idx = prob.max(1)
    return StageOutput(
        depth=hyp.gather(1, idx[:, None])[:, 0], confidence=conf, prob=prob, hypotheses=hyp
    )


def _output(*stages: StageOutput) -> MVSOutput:
    return MVSOutput(stages=list(stages), depth=stages[-1].depth, confidence=stages[-1].confidence)


def test_target_is_nearest_in_depth_and_mask_is_a_per_sample_mean() -> None:
    # planes at depth 2, 4, 8 (descending inverse depth spacing); gt 5.5 is nearer 4 in
    # depth (1.5 vs 2.5) but nearer 8 in inverse depth (0.0568 vs 0.0682)
    hyp = torch.tensor([2.0, 4.0, 8.0]).view(1, 3, 1, 1).expand(2, 3, 1, 2).clone()
    prob = torch.tensor([[0.2, 0.5, 0.3], [0.6, 0.3, 0.1]]).view(2, 3, 1, 1).expand(2, 3, 1, 2)
    prob = prob.clone().requires_grad_(True)
    gt = torch.tensor([[[5.5, 100.0]], [[2.1, 1.0]]])  # 100: beyond the planes -> far end
    mask = torch.tensor([[[True, True]], [[True, False]]])
    loss = _loss()(_output(_stage(prob, hyp)), _batch(gt, mask))
    eps = 1e-6
    sample0 = (-math.log(0.5 + eps) - math.log(0.3 + eps)) / (2 + eps)
    sample1 = -math.log(0.6 + eps) / (1 + eps)
    assert loss.total.item() == pytest.approx((sample0 + sample1) / 2, rel=1e-6)
    assert loss.terms["ce/stage1"].item() == pytest.approx(loss.total.item())
    loss.total.backward()
    assert prob.grad[1, :, 0, 1].abs().sum() == 0  # the masked pixel gets no gradient
    assert prob.grad[0, 1, 0, 0] < 0 and prob.grad[0, 0, 0, 0] == 0


def test_stage_weights_and_strided_targets() -> None:
    H, W = 4, 6
    gt = torch.arange(H * W, dtype=torch.float32).view(1, H, W) + 1
    coarse_h = torch.stack([gt[:, ::2, ::2] - 0.2, gt[:, ::2, ::2] + 5], 1)
    fine_h = torch.stack([gt + 5, gt + 0.3], 1)
    p = torch.tensor([0.25, 0.75])
    coarse = _stage(p.view(1, 2, 1, 1).expand(1, 2, 2, 3), coarse_h)
    fine = _stage(p.view(1, 2, 1, 1).expand(1, 2, H, W), fine_h)
    entry = get_registry().get("loss", "icg.cross_entropy")
    loss = entry.cls(entry.cls.Config(stage_weights=[2.0, 0.5]), 2)
    out = loss(_output(coarse, fine), _batch(gt))
    expected = 2.0 * -math.log(0.25 + 1e-6) + 0.5 * -math.log(0.75 + 1e-6)
    assert out.total.item() == pytest.approx(expected, rel=1e-5)
    assert out.terms["range_err/stage1"].item() == 0.0


def test_stage_weights_must_match_the_stages() -> None:
    entry = get_registry().get("loss", "icg.cross_entropy")
    with pytest.raises(ValueError, match="stage_weights has 3 values for a network with 4"):
        entry.cls(entry.cls.Config(stage_weights=[1, 1, 1]), 4)


def test_stage_stride() -> None:
    assert stage_stride((128, 192), (16, 24)) == 8
    assert stage_stride((65, 90), (9, 12)) == 8
    assert stage_stride((64, 64), (64, 64)) == 1
    with pytest.raises(ValueError, match="not a strided sampling"):
        stage_stride((64, 64), (10, 64))


def test_stage_target_needs_ground_truth() -> None:
    batch = _batch(torch.ones(1, 4, 4))
    batch.depth = None
    stage = _stage(torch.ones(1, 2, 2, 2) / 2, torch.ones(1, 2, 2, 2))
    with pytest.raises(ValueError, match="no ground-truth depth"):
        stage_target(batch, stage)
