"""Known answers of the depth heads: one-hot, two-peak and skewed distributions."""

from __future__ import annotations

import pytest
import torch

from mvskit.geometry import soft_argmax, winner_take_all
from mvskit.testing.batches import assert_samples_independent

# two samples, D = 4, 1 x 2 pixels; sample 1 has its own hypotheses
HYP = torch.tensor(
    [
        [[[800.0, 800.0]], [[600.0, 600.0]], [[500.0, 500.0]], [[400.0, 400.0]]],
        [[[100.0, 100.0]], [[200.0, 200.0]], [[300.0, 300.0]], [[700.0, 700.0]]],
    ],
    dtype=torch.float64,
)


def _prob(columns: list[list[list[float]]]) -> torch.Tensor:
    """``columns[b][x]`` is the distribution over D at pixel x of sample b."""
    return torch.tensor(columns, dtype=torch.float64).permute(0, 2, 1).unsqueeze(2)


ONE_HOT = _prob([[[0, 0, 1, 0], [1, 0, 0, 0]], [[0, 0, 0, 1], [0, 1, 0, 0]]])
TWO_PEAK = _prob([[[0.5, 0, 0, 0.5], [0, 0.3, 0, 0.7]], [[0.4, 0, 0.6, 0], [0.5, 0.5, 0, 0]]])
SKEWED = _prob(
    [[[0.1, 0.2, 0.3, 0.4], [0.7, 0.2, 0.05, 0.05]], [[0.05, 0.05, 0.1, 0.8], [0.6, 0.3, 0.1, 0]]]
)


@pytest.mark.parametrize(
    "prob, depth, confidence",
    [
        (ONE_HOT, [[500, 800], [700, 200]], [[1, 1], [1, 1]]),
        # ties go to the first maximal index
        (TWO_PEAK, [[800, 400], [300, 100]], [[0.5, 0.7], [0.6, 0.5]]),
        (SKEWED, [[400, 800], [700, 100]], [[0.4, 0.7], [0.8, 0.6]]),
    ],
    ids=["one-hot", "two-peak", "skewed"],
)
def test_winner_take_all(prob, depth, confidence) -> None:
    d, c = assert_samples_independent(winner_take_all, [prob, HYP])
    torch.testing.assert_close(d, torch.tensor(depth, dtype=torch.float64).unsqueeze(1))
    torch.testing.assert_close(c, torch.tensor(confidence, dtype=torch.float64).unsqueeze(1))


@pytest.mark.parametrize(
    "prob, depth, confidence",
    [
        (ONE_HOT, [[500, 800], [700, 200]], [[1, 1], [1, 1]]),
        # 0.5 * 800 + 0.5 * 400 = 600 (a plane: prob 0); 0.3 * 600 + 0.7 * 400 = 460 (nearest 500)
        # 0.4 * 100 + 0.6 * 300 = 220 (nearest 200); 0.5 * 100 + 0.5 * 200 = 150 (tie: first)
        (TWO_PEAK, [[600, 460], [220, 150]], [[0, 0], [0, 0.5]]),
        # 80 + 120 + 150 + 160 = 510 (nearest 500); 560 + 120 + 25 + 20 = 725 (nearest 800)
        # 5 + 10 + 30 + 560 = 605 (nearest 700); 60 + 60 + 30 = 150 (tie: first)
        (SKEWED, [[510, 725], [605, 150]], [[0.3, 0.7], [0.8, 0.6]]),
    ],
    ids=["one-hot", "two-peak", "skewed"],
)
def test_soft_argmax(prob, depth, confidence) -> None:
    d, c = assert_samples_independent(soft_argmax, [prob, HYP])
    torch.testing.assert_close(d, torch.tensor(depth, dtype=torch.float64).unsqueeze(1))
    torch.testing.assert_close(c, torch.tensor(confidence, dtype=torch.float64).unsqueeze(1))


def test_soft_argmax_is_differentiable_with_the_hypotheses_as_gradient() -> None:
    prob = SKEWED.clone().requires_grad_(True)
    depth, _ = soft_argmax(prob, HYP)
    depth.sum().backward()
    assert prob.grad is not None
    torch.testing.assert_close(prob.grad, HYP)
