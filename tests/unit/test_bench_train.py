"""The paired step ratios of ``benchmarks/bench_train.py``."""

from __future__ import annotations

import math

import pytest

from benchmarks.bench_train import paired_lines, paired_ratio


def test_the_paired_ratio_is_the_geometric_mean_with_its_interval() -> None:
    est, low, high = paired_ratio([4.0, 2.0], [2.0, 2.0])
    assert est == pytest.approx(math.sqrt(2.0))
    assert low < est < high
    # identical ratios: no spread, the interval closes on the estimate
    est, low, high = paired_ratio([3.0, 6.0, 9.0], [2.0, 4.0, 6.0])
    assert (est, low, high) == pytest.approx((1.5, 1.5, 1.5))
    est, low, high = paired_ratio([3.0], [2.0])
    assert est == pytest.approx(1.5) and math.isnan(low) and math.isnan(high)
    with pytest.raises(ValueError, match="differ in number"):
        paired_ratio([1.0, 2.0], [1.0])


def test_the_lines_say_when_no_difference_is_detectable() -> None:
    rows = [
        {"label": "reference-step", "cpu_steps": [4.0, 4.4, 3.9, 4.2, 4.6]},
        {"label": "trainer", "cpu_steps": [3.4, 3.7, 3.3, 3.6, 3.9]},
        {"label": "trainer-torch-bn", "cpu_steps": [3.5, 3.6, 3.4, 3.5, 4.0]},
        {"label": "end-to-end"},  # no steps of its own in this process
    ]
    lines = paired_lines(rows)
    assert len(lines) == 3
    assert lines[0].startswith("trainer against reference-step, paired over 5 rounds")
    assert lines[0].endswith("faster")
    assert lines[2].startswith("trainer-torch-bn against trainer")
    assert lines[2].endswith("no difference detectable")
    assert paired_lines([{"label": "trainer", "cpu_steps": [1.0]}]) == []
