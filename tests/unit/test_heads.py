"""Known answers of the depth heads: one-hot, two-peak and skewed distributions.

Each sample has two distributions, laid out on a 2 x 2 map as ``[[p0, p1], [p1, p0]]`` so
that rows, columns and the hypothesis axis all have different meanings and sizes.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mvskit.geometry import soft_argmax, upsample_confidence, winner_take_all
from mvskit.testing.batches import assert_samples_independent

# the two pixels p0, p1 of a sample on a 2 x 2 map: [[p0, p1], [p1, p0]]
LAYOUT = torch.tensor([[0, 1], [1, 0]])
# two samples, D = 4; sample 1 has its own hypotheses
PLANES = torch.tensor([[800.0, 600.0, 500.0, 400.0], [100.0, 200.0, 300.0, 700.0]])
HYP = PLANES.to(torch.float64)[:, :, None, None].expand(2, 4, 2, 2).contiguous()


def _prob(columns: list[list[list[float]]]) -> torch.Tensor:
    """``columns[b][p]`` is the distribution over D at pixel p of sample b."""
    per_pixel = torch.tensor(columns, dtype=torch.float64)  # (B, 2, D)
    return per_pixel[:, LAYOUT].permute(0, 3, 1, 2).contiguous()  # (B, D, 2, 2)


def _map(values: list[list[float]]) -> torch.Tensor:
    """``values[b][p]`` laid out as the pixels :math:`(B, 2, 2)`."""
    return torch.tensor(values, dtype=torch.float64)[:, LAYOUT]


ONE_HOT = _prob([[[0, 0, 1, 0], [1, 0, 0, 0]], [[0, 0, 0, 1], [0, 1, 0, 0]]])
TWO_PEAK = _prob([[[0.5, 0, 0, 0.5], [0, 0.3, 0, 0.7]], [[0.4, 0, 0.6, 0], [0.5, 0.5, 0, 0]]])
SKEWED = _prob(
    [[[0.1, 0.2, 0.3, 0.4], [0.7, 0.2, 0.05, 0.05]], [[0.05, 0.05, 0.1, 0.8], [0.6, 0.3, 0.1, 0]]]
)


DISTRIBUTIONS = {"one-hot": ONE_HOT, "two-peak": TWO_PEAK, "skewed": SKEWED}

#: per head and distribution, the depth and confidence maps ``[b][p]``
ANSWERS = {
    winner_take_all: {
        "one-hot": ([[500, 800], [700, 200]], [[1, 1], [1, 1]]),
        # ties go to the first maximal index
        "two-peak": ([[800, 400], [300, 100]], [[0.5, 0.7], [0.6, 0.5]]),
        "skewed": ([[400, 800], [700, 100]], [[0.4, 0.7], [0.8, 0.6]]),
    },
    soft_argmax: {
        "one-hot": ([[500, 800], [700, 200]], [[1, 1], [1, 1]]),
        # 0.5 * 800 + 0.5 * 400 = 600 (a plane: prob 0); 0.3 * 600 + 0.7 * 400 = 460 (nearest 500)
        # 0.4 * 100 + 0.6 * 300 = 220 (nearest 200); 0.5 * 100 + 0.5 * 200 = 150 (tie: first)
        "two-peak": ([[600, 460], [220, 150]], [[0, 0], [0, 0.5]]),
        # 80 + 120 + 150 + 160 = 510 (nearest 500); 560 + 120 + 25 + 20 = 725 (nearest 800)
        # 5 + 10 + 30 + 560 = 605 (nearest 700); 60 + 60 + 30 = 150 (tie: first)
        "skewed": ([[510, 725], [605, 150]], [[0.3, 0.7], [0.8, 0.6]]),
    },
}


@pytest.mark.parametrize(
    ("head", "case"),
    [(head, case) for head in ANSWERS for case in DISTRIBUTIONS],
    ids=lambda v: v if isinstance(v, str) else v.__name__,
)
def test_known_answers(head, case) -> None:
    depth, confidence = ANSWERS[head][case]
    d, c = assert_samples_independent(head, [DISTRIBUTIONS[case], HYP])
    torch.testing.assert_close(d, _map(depth))
    torch.testing.assert_close(c, _map(confidence))


def test_soft_argmax_is_differentiable_with_the_hypotheses_as_gradient() -> None:
    prob = SKEWED.clone().requires_grad_(True)
    depth, _ = soft_argmax(prob, HYP)
    depth.sum().backward()
    assert prob.grad is not None
    torch.testing.assert_close(prob.grad, HYP)


def test_confidence_upsampling_is_exact_on_affine_maps() -> None:
    """``align_corners=True`` bilinear resampling reproduces an affine map exactly: new
    pixel ``(x, y)`` of an ``H x W`` map reads old ``(x (w-1)/(W-1), y (h-1)/(H-1))``."""
    h, w, H, W = 3, 4, 5, 9
    coef = [(0.2, 0.05, 0.1), (0.7, -0.03, 0.02)]  # per sample: c0 + cx x + cy y
    y, x = np.meshgrid(np.arange(h, dtype=float), np.arange(w, dtype=float), indexing="ij")
    small = torch.from_numpy(np.stack([c0 + cx * x + cy * y for c0, cx, cy in coef]))
    Y, X = np.meshgrid(np.arange(H, dtype=float), np.arange(W, dtype=float), indexing="ij")
    X, Y = X * (w - 1) / (W - 1), Y * (h - 1) / (H - 1)
    want = np.stack([c0 + cx * X + cy * Y for c0, cx, cy in coef])
    got = assert_samples_independent(lambda c: upsample_confidence(c, (H, W)), [small])
    np.testing.assert_allclose(got.numpy(), want, rtol=1e-12, atol=1e-12)


def test_confidence_at_its_own_size_is_returned_unchanged() -> None:
    conf = torch.rand(2, 3, 4, dtype=torch.float64)
    assert upsample_confidence(conf, (3, 4)) is conf
