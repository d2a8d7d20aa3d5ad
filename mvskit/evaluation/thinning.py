"""Greedy minimum-spacing thinning of point clouds (the DTU protocol's first step).

Convention: points are visited in a given order (a random permutation in the DTU
protocol); a visited point that is still present is kept and removes every other point
within ``radius`` (inclusive), so the result depends on the order and only on it.

The result is computed without a per-point loop: with the neighbour pairs from a KD-tree,
a point is kept exactly when none of its earlier neighbours is kept, which is decided in
rounds (a point whose earlier neighbours are all decided is decided next). This gives
the same set as the sequential greedy visit, for any order.
"""

from __future__ import annotations

import numpy as np

from mvskit.evaluation.spatial import kd_tree, morton_order

_UNDECIDED, _KEPT, _REMOVED = 0, 1, 2


def thinning_order(n: int, seed: int | None = 0) -> np.ndarray:
    """A permutation of ``n`` points from ``numpy.random.default_rng(seed)``."""
    return np.random.default_rng(seed).permutation(n)


def greedy_independent_set(n: int, pairs: np.ndarray, order: np.ndarray) -> np.ndarray:
    """The points the sequential greedy visit in ``order`` keeps, as a bool mask.

    Args:
        n: number of points.
        pairs: :math:`(M, 2)` int array of neighbouring point indices (each pair once).
        order: the visiting order, a permutation of ``range(n)``.
    """
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.arange(n)
    a, b = pairs[:, 0].astype(np.int64), pairs[:, 1].astype(np.int64)
    swap = rank[a] > rank[b]
    first, second = np.where(swap, b, a), np.where(swap, a, b)  # first is visited earlier
    state = np.zeros(n, dtype=np.uint8)
    while True:
        undecided = state == _UNDECIDED
        if not undecided.any():
            break
        # a kept earlier neighbour removes the point
        hit = second[(state[first] == _KEPT) & undecided[second]]
        state[hit] = _REMOVED
        # a point with no undecided earlier neighbour (and no kept one) is kept
        blocked = np.zeros(n, dtype=bool)
        blocked[second[state[first] == _UNDECIDED]] = True
        state[(state == _UNDECIDED) & ~blocked] = _KEPT
        live = (state[second] == _UNDECIDED) & (state[first] != _REMOVED)
        first, second = first[live], second[live]
    return state == _KEPT


def thin_points(
    points: np.ndarray,
    radius: float = 0.2,
    order: np.ndarray | None = None,
    seed: int | None = 0,
    spatial: np.ndarray | None = None,
) -> np.ndarray:
    """Indices (ascending) of the points greedy thinning keeps.

    Args:
        points: :math:`(N, 3)`.
        radius: minimum spacing; points within ``radius`` (inclusive) of a kept point go.
        order: visiting order (a permutation of ``range(N)``); default
            :func:`thinning_order` with ``seed``.
        seed: seed of the default order.
        spatial: a Morton order of the points if already computed (only speeds it up).
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points: expected shape (N, 3), got {pts.shape}")
    n = len(pts)
    if order is None:
        order = thinning_order(n, seed)
    order = np.asarray(order, dtype=np.int64)
    in_range = order.shape == (n,) and (n == 0 or (order.min() >= 0 and order.max() < n))
    if not in_range or not (np.bincount(order, minlength=n) == 1).all():  # O(n), no sort
        raise ValueError(f"order: expected a permutation of range({n})")
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    pairs = neighbour_pairs(pts, radius, spatial)
    return np.flatnonzero(greedy_independent_set(n, pairs, order))


def neighbour_pairs(
    points: np.ndarray, radius: float, spatial: np.ndarray | None = None
) -> np.ndarray:
    """:math:`(M, 2)` index pairs of points within ``radius`` (inclusive), each pair once."""
    # a tree over points in Morton order is several times faster; the indices map back
    m = morton_order(points) if spatial is None else spatial
    pairs = kd_tree(points[m], pairs=True).query_pairs(radius, output_type="ndarray")
    return m[pairs] if len(pairs) else pairs.reshape(0, 2).astype(np.int64)
