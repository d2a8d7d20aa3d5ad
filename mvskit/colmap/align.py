"""Comparing recovered cameras with known ones: the similarity transform that best maps
one set of camera centres onto another (Umeyama, 1991) and the pose errors after it.

Structure-from-motion recovers cameras up to a similarity (rotation, translation and
scale of the whole scene). With ``world_true = s R world_est + t`` (:func:`umeyama` of
the estimated centres onto the true ones), a camera ``cam_from_world_est = [R_c | t_c]``
becomes ``[R_c R^T | s t_c - R_c R^T t]`` in the true frame (depths scale by ``s``).

- **Rotation error** of a view: the angle (degrees) of ``R_true^T R_aligned``.
- **Relative translation error** of a view: the distance between its aligned and true
  centres divided by the RMS distance of the true centres from their centroid (the size
  of the rig), so it does not depend on the unit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def umeyama(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """The similarity ``(s, R, t)`` minimising ``sum |dst_i - (s R src_i + t)|^2``.

    Args:
        src: :math:`(N, 3)` points, ``N >= 3`` and not all on a line.
        dst: :math:`(N, 3)` the points they should map to.

    Returns:
        scale ``s > 0``, rotation :math:`(3, 3)` (determinant +1), translation :math:`(3,)`.
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3:
        raise ValueError(f"expected two (N, 3) arrays, got {src.shape} and {dst.shape}")
    if len(src) < 3:
        raise ValueError(f"a similarity needs at least 3 points, got {len(src)}")
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - mu_s, dst - mu_d
    var_s = float(np.mean(np.sum(a * a, axis=1)))
    if var_s <= 0:
        raise ValueError("the source points coincide: no similarity is defined")
    cov = b.T @ a / len(src)
    U, S, Vt = np.linalg.svd(cov)
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1.0
    if S[1] <= 1e-12 * max(S[0], 1e-300):
        raise ValueError("the source points lie on a line: the rotation about it is undefined")
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / var_s)
    t = mu_d - s * R @ mu_s
    return s, R, t


@dataclass(frozen=True)
class PoseErrors:
    """Errors of recovered cameras after the similarity alignment (see the module
    docstring). Per-view arrays are in the order the cameras were given.

    Attributes:
        scale, rotation, translation: the similarity ``world_true = s R world_est + t``.
        rotation_deg: :math:`(N,)` rotation error of each view, degrees.
        translation_rel: :math:`(N,)` centre error over the rig's RMS radius.
        rig_radius: the RMS distance of the true centres from their centroid.
    """

    scale: float
    rotation: np.ndarray
    translation: np.ndarray
    rotation_deg: np.ndarray
    translation_rel: np.ndarray
    rig_radius: float

    def summary(self) -> str:
        return (
            f"rotation error max {self.rotation_deg.max():.3g} deg "
            f"(mean {self.rotation_deg.mean():.3g}), relative translation error max "
            f"{self.translation_rel.max():.3g} (mean {self.translation_rel.mean():.3g}), "
            f"scale {self.scale:.6g}"
        )


def centers(cam_from_world: np.ndarray) -> np.ndarray:
    """:math:`(N, 3)` camera centres of :math:`(N, 4, 4)` world-to-camera transforms."""
    E = np.asarray(cam_from_world, dtype=np.float64)
    return -np.einsum("nji,nj->ni", E[:, :3, :3], E[:, :3, 3])


def similarity_from_poses(
    estimated: np.ndarray, true: np.ndarray
) -> tuple[float, np.ndarray, np.ndarray]:
    """The similarity ``(s, R, t)`` with ``world_true = s R world_est + t`` whose rotation
    is the chordal mean of the views' ``R_true_i^T R_est_i`` (the rotation each camera
    pair implies) and whose scale and translation fit the centres by least squares given
    that rotation. Well conditioned where the centres are nearly collinear (cameras on an
    arc), where :func:`umeyama` leaves the rotation about the line undetermined."""
    est = np.asarray(estimated, dtype=np.float64)
    ref = np.asarray(true, dtype=np.float64)
    M = np.einsum("nji,njk->ik", ref[:, :3, :3], est[:, :3, :3])
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    c_est, c_true = centers(est), centers(ref)
    a = c_est - c_est.mean(axis=0)
    b = c_true - c_true.mean(axis=0)
    denom = float(np.sum(a * a))
    if denom <= 0:
        raise ValueError("the estimated centres coincide: no scale is defined")
    s = float(np.sum((a @ R.T) * b) / denom)
    if s <= 0:
        raise ValueError(f"the centres imply a negative scale ({s:.4g}): the poses disagree")
    t = c_true.mean(axis=0) - s * R @ c_est.mean(axis=0)
    return s, R, t


ALIGNMENTS = ("poses", "centers")


def pose_errors(estimated: np.ndarray, true: np.ndarray, align: str = "poses") -> PoseErrors:
    """Aligns ``estimated`` :math:`(N, 4, 4)` cameras to ``true`` ones and measures the
    errors (see the module docstring).

    Args:
        align: ``"poses"`` (:func:`similarity_from_poses`: rotation from the orientations,
            scale and translation from the centres) or ``"centers"`` (:func:`umeyama` on
            the centres alone, which needs centres well spread in 3-D).
    """
    est = np.asarray(estimated, dtype=np.float64)
    ref = np.asarray(true, dtype=np.float64)
    if est.shape != ref.shape or est.shape[1:] != (4, 4):
        raise ValueError(f"expected two (N, 4, 4) arrays, got {est.shape} and {ref.shape}")
    if align not in ALIGNMENTS:
        raise ValueError(f"align must be one of {', '.join(ALIGNMENTS)}, got {align!r}")
    c_est, c_true = centers(est), centers(ref)
    s, R, t = umeyama(c_est, c_true) if align == "centers" else similarity_from_poses(est, ref)
    aligned = (s * (R @ c_est.T)).T + t
    radius = float(np.sqrt(np.mean(np.sum((c_true - c_true.mean(axis=0)) ** 2, axis=1))))
    rel = np.linalg.norm(aligned - c_true, axis=1) / radius
    rot = est[:, :3, :3] @ R.T  # cam_from_true-world of each view
    # |R_a - R_b|_F = 2 sqrt(2) sin(angle / 2): exact, and precise at small angles
    chord = np.linalg.norm(ref[:, :3, :3] - rot, axis=(1, 2)) / (2.0 * np.sqrt(2.0))
    deg = np.degrees(2.0 * np.arcsin(np.clip(chord, 0.0, 1.0)))
    return PoseErrors(s, R, t, deg, rel, radius)
