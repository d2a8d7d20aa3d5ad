"""Source-view selection by the triangulation-angle score of MVSNet's COLMAP import.

Two views ``i`` and ``j`` score, over the points both observe,
``sum exp(-(theta - theta0)^2 / (2 sigma^2))`` where ``theta`` is the angle (degrees) at
the point between the rays to the two camera centres, ``sigma = sigma1`` below ``theta0``
and ``sigma2`` above (defaults 5, 1, 10): pairs with a few degrees of parallax and many
shared points rank first. Each view's sources are the other views by decreasing score.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mvskit.io.pair import ViewPair


def angle_score(
    theta: np.ndarray, theta0: float = 5.0, sigma1: float = 1.0, sigma2: float = 10.0
) -> np.ndarray:
    """The score of triangulation angles ``theta`` (degrees)."""
    sigma = np.where(theta <= theta0, sigma1, sigma2)
    return np.exp(-((theta - theta0) ** 2) / (2.0 * sigma**2))


def view_scores(
    centers: np.ndarray,
    points: np.ndarray,
    visibility: np.ndarray,
    theta0: float = 5.0,
    sigma1: float = 1.0,
    sigma2: float = 10.0,
) -> np.ndarray:
    """Symmetric :math:`(N, N)` pair scores.

    Args:
        centers: :math:`(N, 3)` camera centres.
        points: :math:`(P, 3)` points.
        visibility: :math:`(P, N)` bool, whether view ``n`` observes point ``p``.
    """
    n = len(centers)
    scores = np.zeros((n, n))
    for i in range(n):
        idx = np.flatnonzero(visibility[:, i])
        if idx.size == 0:
            continue
        ray_i = centers[i] - points[idx]
        ray_i /= np.linalg.norm(ray_i, axis=1, keepdims=True)
        for j in range(i + 1, n):
            shared = visibility[idx, j]
            if not shared.any():
                continue
            ray_j = centers[j] - points[idx[shared]]
            ray_j /= np.linalg.norm(ray_j, axis=1, keepdims=True)
            cos = np.clip(np.sum(ray_i[shared] * ray_j, axis=1), -1.0, 1.0)
            s = float(angle_score(np.degrees(np.arccos(cos)), theta0, sigma1, sigma2).sum())
            scores[i, j] = scores[j, i] = s
    return scores


def select_sources(
    scores: np.ndarray, max_sources: int = 10, view_ids: Sequence[int] | None = None
) -> list[ViewPair]:
    """For each view, the other views with a positive score, best first (at most
    ``max_sources``; ties keep the lower id first)."""
    n = len(scores)
    ids = list(view_ids) if view_ids is not None else list(range(n))
    pairs = []
    for i in range(n):
        order = sorted(
            (k for k in range(n) if k != i and scores[i, k] > 0), key=lambda k: (-scores[i, k], k)
        )[:max_sources]
        pairs.append(
            ViewPair(
                ids[i], tuple(ids[k] for k in order), tuple(float(scores[i, k]) for k in order)
            )
        )
    return pairs
