"""Exact hypotheses of the shipped samplers: stage-1 planes and refinement windows.

Expected values are written out by hand (or interpolated with numpy), per sample of a
batch whose samples have their own ranges and previous stages.
"""

from __future__ import annotations

import numpy as np
import torch

from mvskit.components import InverseDepthSampler, LinearDepthSampler
from mvskit.kernel.records import RegularizerSpec, StageContext, StageOutput, StageSpec
from mvskit.testing.batches import assert_samples_independent

F64 = torch.float64


def _context(
    size: tuple[int, int],
    depth_range: list[list[float]],
    previous: StageOutput | None = None,
) -> StageContext:
    B = len(depth_range)
    h, w = size
    return StageContext(
        index=0 if previous is None else 1,
        stride=1,
        intrinsics=torch.eye(3, dtype=F64).expand(B, 2, 3, 3),
        cam_from_world=torch.eye(4, dtype=F64).expand(B, 2, 4, 4),
        depth_range=torch.tensor(depth_range, dtype=F64),
        images=torch.zeros(B, 2, 3, h, w, dtype=F64),
        size=size,
        previous=previous,
    )


def _previous(hypotheses: torch.Tensor, depth: torch.Tensor) -> StageOutput:
    B, D, h, w = hypotheses.shape
    return StageOutput(
        depth=depth,
        confidence=torch.ones(B, h, w, dtype=F64),
        prob=torch.full((B, D, h, w), 1.0 / D, dtype=F64),
        hypotheses=hypotheses,
    )


def _sampler(cls, num: int, ratio: float, first: bool):
    spec = StageSpec(index=0, num_stages=2, stride=1, feature_channels=8)
    if not first:
        prev = RegularizerSpec(
            index=0, num_stages=2, stride=2, feature_channels=8, num_hypotheses=4, cost_channels=8
        )
        spec = StageSpec(index=1, num_stages=2, stride=1, feature_channels=8, previous=prev)
    return cls(cls.Config(num_hypotheses=num, interval_ratio=ratio), spec)


def _run(sampler, make_ctx, *tensors: torch.Tensor) -> torch.Tensor:
    return assert_samples_independent(lambda *ts: sampler(make_ctx(*ts)), list(tensors))


def _planes(values: list[list[float]], size: tuple[int, int]) -> torch.Tensor:
    """``values[b]`` along D at every pixel of ``size``."""
    t = torch.tensor(values, dtype=F64)
    return t[:, :, None, None].expand(*t.shape, *size)


RANGES = [[400.0, 900.0], [100.0, 2000.0]]
RANGE_T = torch.tensor(RANGES, dtype=F64)


def test_first_stage_inverse_planes_are_uniform_in_inverse_depth() -> None:
    sampler = _sampler(InverseDepthSampler, 3, 0.5, first=True)
    hyp = _run(sampler, lambda r: _context((2, 3), r.tolist()), RANGE_T)
    # far to near; the middle plane is the harmonic mean 2 n f / (n + f)
    want = [[900.0, 7200.0 / 13.0, 400.0], [2000.0, 4000.0 / 21.0, 100.0]]
    torch.testing.assert_close(hyp, _planes(want, (2, 3)), rtol=1e-14, atol=0)


def test_first_stage_linear_planes_are_uniform_in_depth() -> None:
    sampler = _sampler(LinearDepthSampler, 3, 0.5, first=True)
    hyp = _run(sampler, lambda r: _context((2, 3), r.tolist()), RANGE_T)
    want = [[400.0, 650.0, 900.0], [100.0, 1050.0, 2000.0]]
    torch.testing.assert_close(hyp, _planes(want, (2, 3)), rtol=1e-14, atol=0)


# previous stages with unequal inverse spacings: only planes 1 and 2 set the window
PREV_INV = [[0.001, 0.0012, 0.0015, 0.002], [0.002, 0.0025, 0.003, 0.0035]]
PREV_DEPTH = [1 / 0.0014, 1 / 0.0031]


def _inverse_refinement(size: tuple[int, int]) -> torch.Tensor:
    sampler = _sampler(InverseDepthSampler, 4, 2.0, first=False)
    prev_hyp = 1.0 / _planes(PREV_INV, (2, 2))
    prev_depth = torch.tensor(PREV_DEPTH, dtype=F64)[:, None, None].expand(2, 2, 2)

    def ctx(h: torch.Tensor, d: torch.Tensor, r: torch.Tensor) -> StageContext:
        return _context(size, r.tolist(), _previous(h, d))

    return _run(sampler, ctx, prev_hyp.contiguous(), prev_depth.contiguous(), RANGE_T)


def test_inverse_refinement_window_is_two_spacings_either_side() -> None:
    # 1/d* +- 2 (1/h[2] - 1/h[1]): 0.0014 +- 0.0006 and 0.0031 +- 0.001, far to near
    want_inv = [
        [0.0008, 0.0012, 0.0016, 0.002],
        [0.0021, 0.0031 - 1 / 3000, 0.0031 + 1 / 3000, 0.0041],
    ]
    want = 1.0 / torch.tensor(want_inv, dtype=F64)
    for size in ((2, 2), (4, 4)):  # at the previous resolution and upsampled x2
        torch.testing.assert_close(
            _inverse_refinement(size), _planes(want.tolist(), size), rtol=1e-12, atol=0
        )


def test_inverse_refinement_is_upsampled_in_inverse_depth() -> None:
    sampler = _sampler(InverseDepthSampler, 3, 1.0, first=False)
    prev_inv = torch.tensor([0.001, 0.002, 0.003, 0.004], dtype=F64)  # spacing 0.001
    prev_hyp = (1.0 / prev_inv)[None, :, None, None].expand(1, 4, 2, 2)
    centre = np.array([[0.002, 0.0022], [0.0025, 0.003]])  # 1/d* per pixel
    prev = _previous(prev_hyp, torch.from_numpy(1.0 / centre)[None])
    hyp = sampler(_context((4, 4), [[100.0, 1000.0]], prev))
    # inverse planes centre + (t - 1/2) 2 * 0.001, t = 0, 1/2, 1 at 2 x 2, then bilinear
    # with aligned corners (output pixel i reads input i (2 - 1) / (4 - 1)) to 4 x 4
    pos = np.arange(4) / 3
    wy, wx = pos[:, None], pos[None, :]
    up = (
        centre[0, 0] * (1 - wy) * (1 - wx)
        + centre[0, 1] * (1 - wy) * wx
        + centre[1, 0] * wy * (1 - wx)
        + centre[1, 1] * wy * wx
    )
    want = np.stack([1.0 / (up + 0.001 * k) for k in (-1, 0, 1)])
    np.testing.assert_allclose(hyp[0].numpy(), want, rtol=1e-12)


def test_linear_refinement_window_is_ratio_spacings_either_side() -> None:
    sampler = _sampler(LinearDepthSampler, 4, 1.5, first=False)
    prev_hyp = _planes([[400.0, 500.0, 600.0, 700.0], [1000.0, 1200.0, 1400.0, 1600.0]], (2, 2))
    prev_depth = torch.tensor([560.0, 1330.0], dtype=F64)[:, None, None].expand(2, 2, 2)

    def ctx(h: torch.Tensor, d: torch.Tensor, r: torch.Tensor) -> StageContext:
        return _context((4, 4), r.tolist(), _previous(h, d))

    hyp = _run(sampler, ctx, prev_hyp.contiguous(), prev_depth.contiguous(), RANGE_T)
    # d* +- 1.5 |h[1] - h[0]|, near to far
    want = [[410.0, 510.0, 610.0, 710.0], [1030.0, 1230.0, 1430.0, 1630.0]]
    torch.testing.assert_close(hyp, _planes(want, (4, 4)), rtol=1e-12, atol=0)
