"""Space-filling-curve order of points: KD-tree builds and queries over points in Morton
(Z-curve) order touch memory coherently, which makes them several times faster; every
result is mapped back, so the order never changes what is computed."""

from __future__ import annotations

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
