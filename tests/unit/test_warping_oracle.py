"""Ray-cast oracle for the plane sweep: warping at the true depth reproduces the reference.

A textured plane is rendered with numpy into every view of random rigs (batches whose
samples have their own cameras), at every stage stride of a cascade network: a stage of
stride ``s`` sees the image through ``K`` with rows 0 and 1 divided by ``s`` (the
convention in :mod:`mvskit.geometry.camera`). The network's own stage context then warps
each rendered source onto the reference at the rendered reference depth; where the point
is seen by the source, the warp must give the reference's texture, up to the error of
bilinear interpolation of a texture whose wavelength is 16 stage pixels or more.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from mvskit.testing.strategies import batched_rigs
from tests.oracles.raycast import stage_warp_errors

H, W = 64, 96
WAVELENGTH = 16.0  # stage pixels or more in every view, at the look-at distance
# Where a wide field of view, a grazing source and the tilt compress the texture to fewer
# than WAVELENGTH / 2 pixels per period (in the reference or at the source pixel), the
# error of bilinear interpolation is no longer small: those pixels are not compared.
# Elsewhere it errs by ~0.003 on average and single pixels reach a few hundredths, so the
# bound is on the 99th percentile (a geometric bug moves most pixels, not a few).
MAX_WAVENUMBER = 2 * math.pi / (WAVELENGTH / 2)
MAX_ERROR = 0.07
MEAN_ERROR = 0.01


def _render(K: np.ndarray, E: np.ndarray, size: tuple[int, int], plane: dict) -> tuple:
    """Texture ``(3, h, w)``, z-depth ``(h, w)`` and the world points ``(h w, 3)`` of the
    plane seen through camera ``K``, ``E`` (cam_from_world)."""
    h, w = size
    y, x = np.meshgrid(np.arange(h, dtype=float), np.arange(w, dtype=float), indexing="ij")
    pix = np.stack([x.ravel(), y.ravel(), np.ones(h * w)])
    R, t = E[:3, :3], E[:3, 3]
    centre = -R.T @ t
    rays = R.T @ np.linalg.solve(K, pix)  # world directions
    n, p0 = plane["normal"], plane["point"]
    lam = (n @ (p0 - centre)) / (n @ rays)
    X = centre[:, None] + lam * rays
    depth = (R @ X + t[:, None])[2]
    rel = (X - p0[:, None]).T
    a, b = rel @ plane["u"], rel @ plane["v"]
    k = plane["k"]
    tex = np.stack(
        [0.5 + 0.2 * np.sin(k * a + ph) + 0.2 * np.cos(k * b + 2 * ph) for ph in (0.3, 1.7, 4.1)]
    )
    return tex.reshape(3, h, w), depth.reshape(h, w), X.T


def _wavenumber(K: np.ndarray, E: np.ndarray, size: tuple[int, int], plane: dict) -> np.ndarray:
    """Per pixel of the view ``K``, ``E``: the texture's largest wavenumber in radians per
    pixel, ``k`` times the steepest gradient of the plane coordinates across pixels."""
    _, _, X = _render(K, E, size, plane)
    rel = X - plane["point"]
    steepest = np.zeros(size)
    for axis in (plane["u"], plane["v"]):
        gy, gx = np.gradient((rel @ axis).reshape(size))
        steepest = np.maximum(steepest, np.hypot(gx, gy))
    return plane["k"] * steepest


def _plane(world_from_ref: np.ndarray, distance: float, tilt: tuple[float, float], k: float):
    n_ref = np.array([tilt[0], tilt[1], -1.0])
    n_ref /= np.linalg.norm(n_ref)
    u_ref = np.cross(n_ref, [0.0, 1.0, 0.0])
    u_ref /= np.linalg.norm(u_ref)
    v_ref = np.cross(n_ref, u_ref)
    Rw = world_from_ref[:3, :3]
    return {
        "normal": Rw @ n_ref,
        "point": world_from_ref[:3, :3] @ np.array([0.0, 0.0, distance]) + world_from_ref[:3, 3],
        "u": Rw @ u_ref,
        "v": Rw @ v_ref,
        "k": k,
    }


@given(
    rig=batched_rigs(num_views=3, height=H, width=W),
    tilts=st.lists(st.tuples(st.floats(-0.4, 0.4), st.floats(-0.4, 0.4)), min_size=3, max_size=3),
)
def test_warp_at_the_true_depth_reproduces_the_reference(rig, tilts) -> None:
    for stride, (worst, mean, seen) in warp_errors(rig, tilts).items():
        assert seen > 0.15, f"stride {stride}: the sources see too little of the plane"
        assert worst < MAX_ERROR and mean < MEAN_ERROR, (
            f"stride {stride}: the warp at the true depth misses the reference texture by "
            f"{worst:.3f} at the 99th percentile and {mean:.4f} on average (tolerances "
            f"{MAX_ERROR}, {MEAN_ERROR})"
        )


def warp_errors(rig: dict, tilts: list) -> dict[int, tuple[float, float, float]]:
    """Per stride: the 99th percentile and the mean of the error where a source sees the
    plane, and the fraction of pixels where it does."""
    B, V = rig["K"].shape[:2]
    # one camera model per sample (each sample its own)
    intrinsics = rig["K"][:, :1].expand(B, V, 3, 3).contiguous()
    K, E = intrinsics.numpy(), rig["cam_from_world"].numpy()

    def render(b: int, stride: int, size: tuple[int, int]) -> tuple:
        images = np.zeros((V, 3, *size))
        valid = np.ones((V - 1, *size), dtype=bool)
        # the wavelength is WAVELENGTH pixels or more in every view, at the look-at point
        focal = min(K[b, :, 0, 0].min(), K[b, :, 1, 1].min()) / stride
        distance = float(rig["distance"][b])
        k = 2 * math.pi * focal / (WAVELENGTH * distance)
        plane = _plane(np.linalg.inv(E[b, 0]), distance, tilts[b], k)
        smooth = []
        for v in range(V):
            Kv = K[b, v].copy()
            Kv[:2] /= stride
            images[v], depth, points = _render(Kv, E[b, v], size, plane)
            smooth.append(_wavenumber(Kv, E[b, v], size, plane) <= MAX_WAVENUMBER)
            if v == 0:
                ref_depth, ref_points = depth, points
        for s in range(1, V):
            Kv = K[b, s].copy()
            Kv[:2] /= stride
            cam = E[b, s, :3, :3] @ ref_points.T + E[b, s, :3, 3:]
            uv = (Kv @ cam)[:2] / (Kv @ cam)[2]
            inside = (
                (cam[2] > 0)
                & (uv[0] >= 1)
                & (uv[0] <= size[1] - 2)
                & (uv[1] >= 1)
                & (uv[1] <= size[0] - 2)
            )
            col = np.clip(np.rint(np.nan_to_num(uv[0])), 0, size[1] - 1).astype(int)
            row = np.clip(np.rint(np.nan_to_num(uv[1])), 0, size[0] - 1).astype(int)
            seen_smooth = inside & smooth[s][row, col]
            valid[s - 1] = seen_smooth.reshape(size) & smooth[0]
        return images, ref_depth, valid

    return {
        stride: (
            float(np.percentile(error[valid], 99)),
            float(error[valid].mean()),
            float(valid.mean()),
        )
        for stride, (error, valid) in stage_warp_errors(rig, intrinsics, (H, W), render).items()
    }
