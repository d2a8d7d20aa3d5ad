"""The compiled loops of :func:`mvskit.evaluation.spatial.grid_nearest` (imports numba).

The functions here are numba-compiled, so mypy, which cannot follow numba's decorators,
does not check this module.
"""

# mypy: ignore-errors

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

#: bits per axis of a packed cell key
AXIS_BITS = 21
_EMPTY = -1
_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}


@numba.njit(**_JIT)
def _slot(key: int, mask: int) -> int:
    """The first hash-table slot of ``key`` (a multiplicative hash of its bits)."""
    x = key ^ (key >> 31)
    x = x * -7046029254386353131  # 0x9E3779B97F4A7C15 as int64; the product wraps
    return (x ^ (x >> 29)) & mask


@numba.njit(**_JIT)
def _axis(v: float, lo: float, inv_h: float) -> int:
    """The cell number along one axis, held within ``[-2, 2^AXIS_BITS + 1]`` (outside the
    grid's keys, so a far query finds no cell rather than an overflowed one)."""
    f = math.floor((v - lo) * inv_h)
    return int(min(max(f, -2.0), float((1 << AXIS_BITS) + 1)))


@numba.njit(**_JIT)
def _cell(p: Any, lo: Any, inv_h: float) -> tuple[int, int, int]:
    return _axis(p[0], lo[0], inv_h), _axis(p[1], lo[1], inv_h), _axis(p[2], lo[2], inv_h)


@numba.njit(**_JIT)
def _key(cx: int, cy: int, cz: int) -> int:
    return (cx << (2 * AXIS_BITS)) | (cy << AXIS_BITS) | cz


@numba.njit(**_JIT, inline="always")
def _probe(keys: Any, key: int) -> int:
    """The slot that holds ``key``, or the empty slot where it would go (linear probing)."""
    mask = keys.shape[0] - 1
    s = _slot(key, mask)
    while keys[s] != _EMPTY and keys[s] != key:
        s = (s + 1) & mask
    return s


@numba.njit(**_JIT, inline="always")
def _find(keys: Any, cells: Any, key: int) -> int:
    """The cell number of ``key``, -1 where no point is in it."""
    s = _probe(keys, key)
    return -1 if keys[s] == _EMPTY else cells[s]


@numba.njit(**_JIT)
def build(points: Any, lo: Any, inv_h: float) -> Any:
    """Groups ``points`` :math:`(N, 3)` by cell; returns the hash table (keys and cell
    numbers), each cell's start in the grouped order, that order and the grouped points."""
    N = points.shape[0]
    size = 1
    while size < 2 * N + 2:
        size *= 2
    keys = np.full(size, _EMPTY, dtype=np.int64)
    cells = np.empty(size, dtype=np.int64)
    cell_of = np.empty(N, dtype=np.int64)
    counts = np.zeros(N + 1, dtype=np.int64)
    n_cells = 0
    for i in range(N):
        cx, cy, cz = _cell(points[i], lo, inv_h)
        key = _key(cx, cy, cz)
        s = _probe(keys, key)
        if keys[s] == _EMPTY:
            keys[s] = key
            cells[s] = n_cells
            n_cells += 1
        c = cells[s]
        cell_of[i] = c
        counts[c + 1] += 1
    start = np.empty(n_cells + 1, dtype=np.int64)
    start[0] = 0
    for c in range(n_cells):
        start[c + 1] = start[c] + counts[c + 1]
    fill = start[:n_cells].copy()
    order = np.empty(N, dtype=np.int64)
    for i in range(N):
        c = cell_of[i]
        order[fill[c]] = i
        fill[c] += 1
    grouped = np.empty((N, 3))
    for j in range(N):
        grouped[j] = points[order[j]]
    return keys, cells, start, order, grouped


@numba.njit(**_JIT)
def nearest(
    grouped: Any,
    start: Any,
    keys: Any,
    cells: Any,
    lo: Any,
    h: float,
    inv_h: float,
    margin: float,
    queries: Any,
    bound2: float,
    out: Any,
) -> None:
    """For each query, the squared distance to its nearest grouped point if below
    ``bound2`` (``inf`` otherwise), written to ``out``; see ``grid_nearest``."""
    limit = (1 << AXIS_BITS) - 1
    for q in range(queries.shape[0]):
        p = queries[q]
        cx, cy, cz = _cell(p, lo, inv_h)
        # distances to the lower and upper faces of the query's cell, made a little
        # smaller so that rounding never prunes a cell that holds a closer point
        fx = p[0] - (lo[0] + cx * h)
        fy = p[1] - (lo[1] + cy * h)
        fz = p[2] - (lo[2] + cz * h)
        lx, hx = max(0.0, fx - margin), max(0.0, h - fx - margin)
        ly, hy = max(0.0, fy - margin), max(0.0, h - fy - margin)
        lz, hz = max(0.0, fz - margin), max(0.0, h - fz - margin)
        best = bound2
        for step in range(27):
            # the query's own cell first (offsets 0), then the others
            ox = (step // 9 + 1) % 3 - 1
            oy = (step // 3 % 3 + 1) % 3 - 1
            oz = (step % 3 + 1) % 3 - 1
            gx = 0.0 if ox == 0 else (lx if ox < 0 else hx)
            gy = 0.0 if oy == 0 else (ly if oy < 0 else hy)
            gz = 0.0 if oz == 0 else (lz if oz < 0 else hz)
            box = gx * gx + gy * gy + gz * gz
            if box >= best:
                continue
            nx, ny, nz = cx + ox, cy + oy, cz + oz
            if nx < 0 or ny < 0 or nz < 0 or nx > limit or ny > limit or nz > limit:
                continue
            c = _find(keys, cells, _key(nx, ny, nz))
            if c < 0:
                continue
            for j in range(start[c], start[c + 1]):
                dx = p[0] - grouped[j, 0]
                dy = p[1] - grouped[j, 1]
                dz = p[2] - grouped[j, 2]
                d2 = dx * dx + dy * dy + dz * dz
                if d2 < best:
                    best = d2
        out[q] = best if best < bound2 else math.inf
