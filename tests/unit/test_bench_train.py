"""The paired step ratios of ``benchmarks/bench_train.py``."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from benchmarks.bench_train import paired_lines, paired_ratio, rest_line
from benchmarks.bench_train_ops import convolution_shapes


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


def test_the_rest_line_gives_the_share_the_rest_would_have_to_fall_to() -> None:
    # reference 3.0 s, trainer 2.4 s, its convolutions 1.5 s: for 1.5x the trainer needs
    # 2.0 s, its rest 0.5 of 0.9 s now
    line = rest_line([3.0, 3.0], [2.4, 2.4], [1.5, 1.5])
    assert "would have to fall to 56% of its time now" in line
    assert "95 % interval 56% to 56% over 2 rounds" in line
    # convolutions alone slower than the reference over 1.5: not reachable at all
    line = rest_line([3.0, 3.0, 3.0], [3.0, 3.0, 3.0], [2.5, 2.5, 2.6])
    assert line.endswith("not reachable by the rest alone)")
    assert rest_line([3.0], [2.0], [2.5]).startswith("the trainer's step took no longer")
    rows = [
        {"label": "reference-step", "cpu_steps": [3.0, 3.2]},
        {"label": "trainer", "cpu_steps": [2.4, 2.5]},
        {"label": "convolutions", "cpu_steps": [1.5, 1.6]},
    ]
    lines = paired_lines(rows)
    assert lines[1].startswith("convolutions against reference-step, paired over 2 rounds")
    assert lines[-1].startswith("for 1.5x reference-step's samples/s")


def _tiny_spec(**extra: object) -> dict:
    """A benchmark spec of a 32x64, 3-view, batch-1 ICG-MVSNet step on 1 thread."""
    base = {"threads": 1, "size": [32, 64], "views": 3, "batch": 1}
    return {**base, "config": "icg_mvsnet", "overrides": [], **extra}


def test_the_convolutions_row_replays_the_trainers_convolutions() -> None:
    from benchmarks.bench_train import _steps, rows_of

    spec = _tiny_spec(rows=["convolutions"])
    assert rows_of(spec) == ["reference-step", "convolutions"]
    calls: list[str] = []

    class Count(torch.overrides.TorchFunctionMode):
        def __torch_function__(self, func, types, args=(), kwargs=None):  # type: ignore[no-untyped-def]
            if func in (F.conv2d, F.conv_transpose2d):
                calls.append(func.__name__)
            return func(*args, **(kwargs or {}))

    shapes = convolution_shapes("icg_mvsnet", (32, 64), 3, 1)
    replay = _steps(spec, only="convolutions")["convolutions"]
    with Count():
        replay()
    assert len(calls) == sum(shapes.values())


def test_the_memory_row_counts_the_step_from_a_reset_peak() -> None:
    """A peak reached before the reset does not count after it, and the memory row's
    step peak is a positive figure from such a reset."""
    from benchmarks.bench_train import _peak_bytes, _reset_peak, _rss_bytes, memory

    if not _reset_peak():
        pytest.skip("this kernel cannot reset a process's peak resident memory")
    start = _rss_bytes()
    big = torch.ones(64 * 2**20, dtype=torch.uint8)  # 64 MiB, resident
    assert _peak_bytes() >= start + 60 * 2**20
    del big
    assert _reset_peak()
    assert _peak_bytes() < start + 32 * 2**20

    result = memory(_tiny_spec(row="trainer"))
    assert result["peak_reset"]
    assert 0 < result["step_peak_bytes"] < 2**30
