"""Space-filling-curve order of points: KD-tree builds and queries over points in Morton
(Z-curve) order touch memory coherently, which makes them several times faster; every
result is mapped back, so the order never changes what is computed."""

from __future__ import annotations

import itertools
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from scipy.spatial import cKDTree

_BITS = 21

#: cKDTree build options for nearest-neighbour queries: sliding-midpoint splits without
#: node shrinking, 64-point leaves. They build 2-3x faster than the default median splits
#: with shrunk nodes, and queries far from the data (outliers millimetres off a scanned
#: surface) run about 5x faster. Results do not depend on the options: a query gives the
#: exact nearest distance, computed the same way.
NEAREST_TREE = {"balanced_tree": False, "compact_nodes": False, "leafsize": 64}
#: for fixed-radius pair searches (thinning) shrunk nodes pay off
PAIRS_TREE = {"balanced_tree": False, "compact_nodes": True}


def kd_tree(points: np.ndarray, pairs: bool = False) -> cKDTree:
    """A :class:`scipy.spatial.cKDTree` over ``points`` built with :data:`NEAREST_TREE`
    (or :data:`PAIRS_TREE` for ``query_pairs``)."""
    return cKDTree(points, **(PAIRS_TREE if pairs else NEAREST_TREE))


def _spread(v: np.ndarray) -> np.ndarray:
    """Inserts two zero bits between the 21 low bits of ``v``."""
    v = v & 0x1FFFFF
    v = (v | v << 32) & 0x1F00000000FFFF
    v = (v | v << 16) & 0x1F0000FF0000FF
    v = (v | v << 8) & 0x100F00F00F00F00F
    v = (v | v << 4) & 0x10C30C30C30C30C3
    return (v | v << 2) & 0x1249249249249249


def morton_order(points: np.ndarray) -> np.ndarray:
    """A permutation that sorts :math:`(N, 3)` points along the Morton curve of their
    bounding box (21 bits per axis)."""
    p = np.asarray(points, dtype=np.float64)
    if len(p) == 0:
        return np.zeros(0, dtype=np.int64)
    lo = p.min(0)
    extent = float((p.max(0) - lo).max())
    scale = ((1 << _BITS) - 1) / extent if extent > 0 else 0.0
    q = ((p - lo) * scale).astype(np.int64)
    key = _spread(q[:, 0]) | (_spread(q[:, 1]) << 1) | (_spread(q[:, 2]) << 2)
    return np.argsort(key)


#: a cell edge is this much longer than the search bound, so that rounding in the cell
#: numbers never puts a point within the bound more than one cell away
_EDGE_SLACK = 1e-6
#: queries per thread at least, where the queries are shared out
_MIN_SHARE = 16384


def grid_nearest(
    tree_points: np.ndarray, queries: np.ndarray, bound: float, workers: int = 1
) -> np.ndarray | None:
    """Distance of each query to its nearest tree point where it is below ``bound``
    (``inf`` elsewhere), from a hashed grid of cells of edge ``bound``; compiled (numba).

    The exact distances of :meth:`scipy.spatial.cKDTree.query` with
    ``distance_upper_bound=bound`` (``sqrt`` of ``((dx^2 + dy^2) + dz^2)`` in float64,
    strict ``d^2 < bound^2``): every point within the bound of a query lies in the 27
    cells around the query's, which are searched, own cell first, skipping the cells
    whose box is farther than the best distance found. Where the grid would need more than
    2^21 cells along an axis it returns None (use a KD-tree). ``workers`` threads (-1: one
    per core) share the queries.
    """
    pts = np.ascontiguousarray(tree_points, dtype=np.float64)
    qs = np.ascontiguousarray(queries, dtype=np.float64)
    out = np.full(len(qs), np.inf)
    if len(pts) == 0 or len(qs) == 0:
        return out
    from mvskit.evaluation import _grid_kernel as k  # lazy: numba, where a loop runs

    h = float(bound) * (1 + _EDGE_SLACK)
    lo = pts.min(0)
    if float((pts.max(0) - lo).max()) / h >= (1 << k.AXIS_BITS) - 2:
        return None
    keys, cells, start, _, grouped = k.build(pts, lo, 1.0 / h)
    margin = h * 1e-9 + float(np.abs(lo).max() + np.abs(qs).max()) * 1e-14

    def run(part: slice) -> None:
        k.nearest(
            grouped, start, keys, cells, lo, h, 1.0 / h, margin, qs[part], bound * bound, out[part]
        )

    threads = (os.cpu_count() or 1) if workers < 0 else max(1, workers)
    if threads == 1 or len(qs) < 2 * _MIN_SHARE:
        run(slice(None))
    else:
        # contiguous shares keep each thread's queries coherent (Morton order)
        parts = min(4 * threads, len(qs) // _MIN_SHARE)
        edges = np.linspace(0, len(qs), parts + 1).astype(int)
        with ThreadPoolExecutor(threads) as pool:
            list(pool.map(run, [slice(a, b) for a, b in itertools.pairwise(edges)]))
    return np.sqrt(out)
