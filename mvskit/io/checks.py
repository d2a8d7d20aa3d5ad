"""Plausibility checks of camera values, shared by every reader that produces cameras.

Each check returns ``None`` when the value is fine, or a sentence saying what is wrong and
what was expected; the reader adds the file and line.
"""

from __future__ import annotations

import numpy as np

#: Largest ``|R R^T - I|`` entry accepted for a rotation written with a few decimals.
ROTATION_TOLERANCE = 2e-3


def _fmt(values: np.ndarray) -> str:
    return np.array2string(np.asarray(values, dtype=np.float64), precision=6, separator=", ")


def finite_problem(values: np.ndarray, what: str) -> str | None:
    if np.all(np.isfinite(values)):
        return None
    return f"{what} holds non-finite values (nan or inf): {_fmt(values)}"


def rotation_problem(R: np.ndarray, tolerance: float = ROTATION_TOLERANCE) -> str | None:
    """``R`` must be orthonormal with determinant +1 (a reflection or a scaled matrix is not
    a rotation; a camera-from-world transform never holds either)."""
    R = np.asarray(R, dtype=np.float64)
    err = float(np.abs(R @ R.T - np.eye(3)).max())
    det = float(np.linalg.det(R))
    if err > tolerance:
        return (
            f"the extrinsic's 3x3 block is not a rotation: R R^T differs from the identity "
            f"by {err:.3g} (expected < {tolerance:g}; det {det:.4g})"
        )
    if det < 0:
        return f"the extrinsic's 3x3 block is a reflection (det {det:.4g}), not a rotation"
    return None


def extrinsic_problem(T: np.ndarray, tolerance: float = ROTATION_TOLERANCE) -> str | None:
    T = np.asarray(T, dtype=np.float64)
    if np.abs(T[3] - np.array([0.0, 0.0, 0.0, 1.0])).max() > 1e-6:
        return f"the extrinsic's last row is {_fmt(T[3])}, expected [0, 0, 0, 1]"
    return rotation_problem(T[:3, :3], tolerance)


def intrinsic_problem(K: np.ndarray) -> str | None:
    """``K`` must be ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` with positive focal lengths."""
    K = np.asarray(K, dtype=np.float64)
    if np.abs(K[2] - np.array([0.0, 0.0, 1.0])).max() > 1e-6 or abs(K[1, 0]) > 1e-6:
        return (
            f"the intrinsic matrix {_fmt(K)} is not of the form "
            "[[fx, s, cx], [0, fy, cy], [0, 0, 1]]"
        )
    fx, fy = float(K[0, 0]), float(K[1, 1])
    if fx <= 0 or fy <= 0 or abs(np.linalg.det(K)) < 1e-12:
        return (
            f"singular intrinsics: fx = {fx:g}, fy = {fy:g} "
            "(expected positive focal lengths in pixels)"
        )
    return None


def depth_range_problem(
    depth_min: float, depth_max: float | None = None, interval: float | None = None
) -> str | None:
    """A depth range must be positive and increasing."""
    if not np.isfinite(depth_min) or depth_min <= 0:
        return f"depth_min is {depth_min:g}; expected a positive z-depth"
    if interval is not None and (not np.isfinite(interval) or interval <= 0):
        return f"depth_interval is {interval:g}; expected a positive step"
    if depth_max is not None:
        if not np.isfinite(depth_max):
            return f"depth_max is {depth_max:g}; expected a finite depth"
        if depth_max == depth_min:
            return f"empty depth range: depth_min = depth_max = {depth_min:g}"
        if depth_max < depth_min:
            return f"inverted depth range: depth_max {depth_max:g} < depth_min {depth_min:g}"
    return None
