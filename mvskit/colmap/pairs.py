"""Which image pairs structure-from-motion matches (``mvskit sfm --matching``).

- ``exhaustive``: every pair, ``N (N - 1) / 2`` of them; the most robust choice, for a
  few hundred images at most.
- ``sequential``: images in name order (natural order: ``IMG_2`` before ``IMG_10``), each
  matched with the next ``overlap`` images and, as COLMAP's sequential matcher does, with
  the images ``2, 4, 8, ..., 2^(overlap - 1)`` places after it (``N overlap`` pairs at
  most, linear in ``N``): for videos and walk-arounds shot in order. It needs no
  vocabulary tree (COLMAP's loop detection does, and is not used).
- ``auto``: exhaustive up to :data:`AUTO_EXHAUSTIVE_MAX` images, sequential above.

Pairs are ``(i, j)`` indices into the image list with ``i < j``, sorted.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

MATCHING_MODES = ("auto", "exhaustive", "sequential")
#: ``auto`` matches exhaustively up to this many images (4950 pairs), sequentially above
AUTO_EXHAUSTIVE_MAX = 100


def natural_key(name: str) -> tuple:
    """Sort key that orders the digits of a name by value (``a2`` before ``a10``)."""
    return tuple(int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name))


def resolve_matching(mode: str, num_images: int) -> str:
    """The mode ``auto`` stands for with ``num_images`` images (others are returned)."""
    if mode not in MATCHING_MODES:
        raise ValueError(f"matching must be one of {', '.join(MATCHING_MODES)}, got {mode!r}")
    if mode == "auto":
        return "exhaustive" if num_images <= AUTO_EXHAUSTIVE_MAX else "sequential"
    return mode


def exhaustive_pairs(num_images: int) -> list[tuple[int, int]]:
    """Every pair ``(i, j)``, ``i < j``."""
    return [(i, j) for i in range(num_images) for j in range(i + 1, num_images)]


def sequential_pairs(num_images: int, overlap: int = 10) -> list[tuple[int, int]]:
    """Each image with the next ``overlap`` ones and those ``2^k`` places after it for
    ``k < overlap`` (see the module docstring)."""
    if overlap < 1:
        raise ValueError(f"overlap must be at least 1, got {overlap}")
    found: set[tuple[int, int]] = set()
    for i in range(num_images):
        for k in range(overlap):
            for j in (i + k + 1, i + (1 << k)):
                if j < num_images:
                    found.add((i, j))
    return sorted(found)


def image_pairs(mode: str, num_images: int, overlap: int = 10) -> list[tuple[int, int]]:
    """The pairs of ``mode`` (``auto`` resolved by :func:`resolve_matching`)."""
    resolved = resolve_matching(mode, num_images)
    if resolved == "exhaustive":
        return exhaustive_pairs(num_images)
    return sequential_pairs(num_images, overlap)


def pair_lines(names: Sequence[str], pairs: Sequence[tuple[int, int]]) -> str:
    """The pairs as COLMAP's match list (``NAME1 NAME2`` per line)."""
    return "".join(f"{names[i]} {names[j]}\n" for i, j in pairs)
