"""The packed vote counter and the comparison level counts against plain references."""

from __future__ import annotations

import math

import pytest
import torch

from mvskit.fusion.consistency import ConsistencyLevels, _Bounds, _LevelCounter
from mvskit.fusion.dynamic import dynamic_levels
from mvskit.fusion.remap import PaddedImages, remap_bilinear


def _plain_pass_level(first: torch.Tensor, need: list[int], L: int) -> tuple[torch.Tensor, ...]:
    """The first level j with #(first <= j) >= need_j (L: none), and #(first < L)."""
    level = torch.full((first.shape[1],), L, dtype=torch.uint8)
    for p in range(first.shape[1]):
        for j in range(L):
            if int((first[:, p] <= j).sum()) >= need[j]:
                level[p] = j
                break
    return level, (first < L).sum(0)


@pytest.mark.parametrize(
    ("S", "start", "end"), [(1, 1, 10), (4, 2, 10), (10, 1, 10), (15, 1, 11), (16, 1, 10)]
)
def test_packed_votes_equal_the_plain_count(S: int, start: int, end: int) -> None:
    levels = dynamic_levels(start, end, 0.5, 0.001, "log")
    counter = _LevelCounter(levels, S, torch.float64, torch.device("cpu"))
    assert counter.packed == (S <= 15 and len(levels) <= 11)
    g = torch.Generator().manual_seed(S * 100 + start)
    L = len(levels)
    # biased towards consistent sources so that every level passes somewhere
    first = torch.minimum(
        torch.randint(0, L + 1, (S, 400), generator=g),
        torch.randint(0, L + 1, (S, 400), generator=g),
    ).to(torch.uint8)
    first[:, 0] = L  # no source consistent
    first[:, 1] = 0  # all consistent at the tightest level
    level, n_last = counter.pass_level(first)
    need = [n if n <= S else S + 1 for n in levels.min_views]
    want_level, want_n = _plain_pass_level(first.long(), need, L)
    assert torch.equal(level, want_level)
    assert torch.equal(n_last.long(), want_n)
    assert int(level[0]) == L and int(level[1]) == 0


def test_relative_counts_by_comparison_equal_bucketize_and_send_nan_above() -> None:
    bounds = dynamic_levels(1, 10, 0.5, 0.001, "log").relative
    b = _Bounds(bounds, torch.float32, torch.device("cpu"))
    assert b.scale is None and b.L <= b.COMPARE_MAX
    values = torch.tensor(bounds, dtype=torch.float32)
    err = torch.cat(
        (
            torch.rand(3, 2000, generator=torch.Generator().manual_seed(1)) * 1.2e-3,
            values.repeat(3, 1),  # exactly on each bound: counts it (<=)
            torch.nextafter(values, torch.tensor(0.0)).repeat(3, 1),
        ),
        dim=1,
    )
    err[0, 5] = math.nan
    err[1, 7] = math.inf
    got = b.count_below(err)
    want = torch.bucketize(err, values, right=True)
    want[0, 5] = len(bounds)
    assert got.dtype == torch.uint8
    assert torch.equal(got.long(), want)


def test_pixel_counts_are_a_floor_for_half_pixel_levels() -> None:
    b = _Bounds(
        ConsistencyLevels((0.5, 1.0, 1.5), (1, 1, 1), (1, 2, 3)).pixel,
        torch.float64,
        torch.device("cpu"),
    )
    err = torch.tensor([[0.0, 0.49, 0.5, 1.2, 1.5, 7.0, math.nan, math.inf]], dtype=torch.float64)
    assert b.count_below(err).tolist() == [[0, 0, 1, 2, 3, 3, 3, 3]]


def test_padded_images_from_maps_equal_the_stacked_tensor() -> None:
    g = torch.Generator().manual_seed(4)
    maps = [torch.rand(5, 7, generator=g) for _ in range(3)]
    a, b = PaddedImages(torch.stack(maps)), PaddedImages(maps)
    assert torch.equal(a.flat, b.flat) and a.shape == b.shape == (3, 5, 7)
    x = torch.rand(3, 50, generator=g) * 9 - 1
    y = torch.rand(3, 50, generator=g) * 7 - 1
    assert torch.equal(remap_bilinear(a, x, y), remap_bilinear(b, x, y))
    with pytest.raises(ValueError, match="one size"):
        PaddedImages([torch.zeros(5, 7), torch.zeros(5, 6)])
