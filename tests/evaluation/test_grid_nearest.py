"""The hashed-grid nearest-neighbour search gives cKDTree's distances, to the bit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from mvskit.evaluation.spatial import grid_nearest


def _kd(tree_points: np.ndarray, queries: np.ndarray, bound: float) -> np.ndarray:
    d, _ = cKDTree(tree_points).query(queries, k=1, distance_upper_bound=bound)
    return d


def _assert_same(got: np.ndarray | None, want: np.ndarray) -> None:
    assert got is not None
    assert np.array_equal(np.isinf(got), np.isinf(want))
    assert np.array_equal(got.view(np.int64), want.view(np.int64))


def _clouds(seed: int) -> dict[str, tuple[np.ndarray, np.ndarray, float]]:
    rng = np.random.default_rng(seed)
    surface = rng.random((20000, 2)) * 40 - 20
    z = 3 * np.sin(surface[:, 0] / 5)
    tree = np.c_[surface, z]
    noisy = tree[rng.permutation(len(tree))[:8000]] + rng.normal(scale=0.3, size=(8000, 3))
    far = rng.random((500, 3)) * 200 - 100  # mostly outside the tree's box
    # on a lattice of the cell edge: points and queries on cell faces and corners
    lattice = np.stack(np.meshgrid(*[np.arange(-4, 5) * 0.5] * 3), -1).reshape(-1, 3)
    dupes = np.repeat(tree[:50], 3, axis=0)
    offset = np.array([1e5, -2e5, 3e4])
    return {
        "surface": (tree, np.concatenate([noisy, far]), 1.0),
        "lattice": (lattice, np.concatenate([lattice, lattice + 0.25, lattice * 1.5]), 0.5),
        "duplicates": (dupes, np.concatenate([dupes, dupes + 1e-9]), 0.2),
        "far from the origin": (tree + offset, noisy + offset, 1.0),
        "tiny bound": (tree, noisy, 1e-3),
    }


@pytest.mark.parametrize("case", list(_clouds(0)))
def test_grid_equals_kd_tree(case: str) -> None:
    tree, queries, bound = _clouds(0)[case]
    _assert_same(grid_nearest(tree, queries, bound), _kd(tree, queries, bound))


def test_a_distance_equal_to_the_bound_is_outside() -> None:
    tree = np.array([[0.0, 0.0, 0.0]])
    queries = np.array([[0.5, 0.0, 0.0], [np.nextafter(0.5, 0), 0.0, 0.0], [0.0, 0.3, 0.4]])
    got = grid_nearest(tree, queries, 0.5)
    _assert_same(got, _kd(tree, queries, 0.5))
    assert np.isinf(got[0]) and got[1] < 0.5


def test_threads_share_the_queries_without_changing_them() -> None:
    tree, queries, bound = _clouds(1)["surface"]
    queries = np.tile(queries, (5, 1))
    one = grid_nearest(tree, queries, bound, workers=1)
    two = grid_nearest(tree, queries, bound, workers=2)
    _assert_same(two, one)  # type: ignore[arg-type]


def test_an_extent_beyond_the_keys_asks_for_a_kd_tree() -> None:
    tree = np.array([[0.0, 0.0, 0.0], [3e6, 0.0, 0.0]])
    assert grid_nearest(tree, tree, 1.0) is None
    assert np.array_equal(grid_nearest(tree[:0], tree, 1.0), np.full(2, np.inf))
    assert grid_nearest(tree, tree[:0], 1.0).shape == (0,)


@settings(max_examples=80, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 300),
    m=st.integers(1, 200),
    scale=st.sampled_from([0.01, 1.0, 30.0]),
    bound=st.sampled_from([0.05, 0.3, 1.0, 5.0]),
    quantise=st.booleans(),
)
def test_grid_equals_kd_tree_on_random_clouds(seed, n, m, scale, bound, quantise) -> None:
    rng = np.random.default_rng(seed)
    tree = rng.normal(size=(n, 3)) * scale
    queries = np.concatenate([rng.normal(size=(m, 3)) * scale, tree[: m // 3] + 1e-12])
    if quantise:  # coordinates on multiples of the bound: exactly on cell faces
        tree, queries = np.round(tree / bound) * bound, np.round(queries / bound) * bound
    _assert_same(grid_nearest(tree, queries, bound), _kd(tree, queries, bound))
