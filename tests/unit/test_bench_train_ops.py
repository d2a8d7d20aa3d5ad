"""``benchmarks/bench_train_ops.py``: the convolution-rate section (what it records
and the matrix-product sizes it compares with) and the gated sums."""

from __future__ import annotations

from collections import Counter

import torch
import torch.nn.functional as F

from benchmarks.bench_train_ops import (
    _product_sizes,
    _time_convolution,
    bench_gates,
    bench_taps,
    convolution_shapes,
    depth_tap_shapes,
    print_convolutions,
)


def test_every_convolution_of_a_training_forward_is_recorded() -> None:
    shapes = convolution_shapes("icg_mvsnet", (64, 128), 3, 1)
    kinds = {key[0] for key in shapes}
    assert kinds == {"conv", "deconv"}
    # the pyramid's first convolution, on the images, once per view
    first = ("conv", (1, 3, 64, 128), (8, 3, 3, 3), (1, 1), (1, 1), (0, 0), False)
    assert shapes[first] == 3
    # the regularizers' planes are channels-last
    assert any(key[-1] for key in shapes) and not all(key[-1] for key in shapes)


def test_the_product_sizes_count_the_convolution_work() -> None:
    conv = ("conv", (2, 16, 20, 30), (8, 16, 5, 5), (2, 2), (2, 2), (0, 0), False)
    y = F.conv2d(torch.zeros(2, 16, 20, 30), torch.zeros(8, 16, 5, 5), None, 2, 2)
    assert _product_sizes(conv) == (2 * y.shape[2] * y.shape[3], 16 * 25, 8)
    deconv = ("deconv", (2, 16, 10, 12), (16, 4, 3, 3), (2, 2), (1, 1), (1, 1), True)
    assert _product_sizes(deconv) == (2 * 10 * 12, 16, 4 * 9)


def test_a_convolution_is_timed_against_its_products(capsys) -> None:
    key = ("deconv", (2, 8, 6, 8), (8, 4, 3, 3), (2, 2), (1, 1), (1, 1), True)
    row = _time_convolution(key, 3)
    assert row["conv"] > 0 and row["product"] > 0
    assert row["gflop"] == 2 * 3 * (2 * 6 * 8) * 8 * (4 * 9) / 1e9
    images = ("conv", (1, 3, 8, 8), (4, 3, 3, 3), (1, 1), (1, 1), (0, 0), False)
    # no input gradient for the images: two products, not three
    assert _time_convolution(images, 1)["gflop"] == 2 * 2 * 64 * 27 * 4 / 1e9
    print_convolutions([{"key": key, "calls": 2, **row}])
    out = capsys.readouterr().out
    assert "deconv (2, 8, 6, 8) w(8, 4, 3, 3) s2 cl" in out and "per training step" in out


def test_the_gates_are_timed_both_ways_at_the_three_lateral_levels() -> None:
    import mvskit_icg.ivf_fpn as ivf

    rows = bench_gates((16, 24), batch=1, views=3, repeats=1)
    assert [r["shape"] for r in rows] == [(1, 64, 4, 6), (1, 64, 8, 12), (1, 64, 16, 24)]
    assert all(r["calls"] == 3 and r["torch"] > 0 and r["mvskit"] > 0 for r in rows)
    # the output and all four gradients of the two paths agree
    assert max(r["diff"] for r in rows) < 1e-5
    assert ivf.COMPILED_GATES


def test_the_depth_taps_of_a_training_forward_are_recorded_and_timed() -> None:
    from mvskit.nn import layers

    shapes = depth_tap_shapes("icg_mvsnet", (64, 128), views=3, batch=2)
    # four stages, three depth-3 layers of reg2d each, one call per forward
    assert sum(shapes.values()) == 12 and all(calls == 1 for calls in shapes.values())
    # stage 4 (full size, 4 planes): the first depth-3 layer at half size, 2b channels
    assert ((8, 20, 32, 64), True, (20, 20, 3, 3, 3), 4) in shapes
    rows = bench_taps(Counter({((8, 20, 32, 48), True, (20, 20, 3, 3, 3), 4): 1}), repeats=1)
    assert len(rows) == 1 and rows[0]["diff"] < 1e-4 and rows[0]["calls"] == 1
    assert layers.DEPTH_TAP_VIEWS
