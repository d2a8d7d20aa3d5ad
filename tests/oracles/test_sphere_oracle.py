"""Ray-cast sphere oracle: warping at the true depth reproduces the reference view.

A sphere with a solid texture (a function of the world point, so every view sees the same
surface) sits at the look-at point of random rigs, whose samples have their own cameras and
depth ranges. It is ray-cast with numpy into every view at every stage stride of a cascade
network (a stage of stride ``s`` sees the image through ``K`` with rows 0 and 1 divided by
``s``). The network's own stage context then warps each source onto the reference at the
ray-cast reference depth, which differs at every pixel. Where the reference pixel is on the
sphere, the point faces both cameras by more than :data:`MIN_COSINE` (no occlusion by the
sphere itself, no grazing view) and every source pixel the bilinear sample reads is on the
sphere, the warp must give the reference's texture, up to the error of interpolating a
texture whose wavelength is 16 stage pixels or more at the sphere's centre.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from mvskit.testing.strategies import batched_rigs
from tests.oracles.raycast import stage_warp_errors

H, W = 96, 128
WAVELENGTH = 16.0
MIN_COSINE = 0.5
# the same tolerances as the plane oracle: a geometric bug moves most pixels, not a few
MAX_ERROR = 0.07
MEAN_ERROR = 0.01


def _cast(K: np.ndarray, E: np.ndarray, size: tuple[int, int], sphere: dict) -> dict:
    """Per pixel of camera ``K``, ``E`` (cam_from_world): whether its ray hits the sphere,
    the z-depth and world point of the first hit, and the cosine between the surface normal
    and the direction to the camera."""
    h, w = size
    y, x = np.meshgrid(np.arange(h, dtype=float), np.arange(w, dtype=float), indexing="ij")
    pix = np.stack([x.ravel(), y.ravel(), np.ones(h * w)])
    R, t = E[:3, :3], E[:3, 3]
    eye = -R.T @ t
    rays = R.T @ np.linalg.solve(K, pix)  # world directions with unit z in the camera
    oc = eye - sphere["centre"]
    a = (rays * rays).sum(0)
    b = rays.T @ oc
    c = oc @ oc - sphere["radius"] ** 2
    disc = b * b - a * c
    hit = disc > 0
    lam = np.where(hit, (-b - np.sqrt(np.where(hit, disc, 0.0))) / a, np.nan)  # = z-depth
    X = eye[:, None] + lam * rays
    normal = (X - sphere["centre"][:, None]) / sphere["radius"]
    to_eye = eye[:, None] - X
    cosine = (normal * to_eye).sum(0) / np.linalg.norm(to_eye, axis=0)
    return {
        "hit": hit.reshape(h, w),
        "depth": lam.reshape(h, w),
        "points": X.T,
        "cosine": cosine,
    }


def _texture(points: np.ndarray, sphere: dict) -> np.ndarray:
    """Solid texture :math:`(3, N)` of world points :math:`(N, 3)`."""
    k, (u, v, n) = sphere["k"], sphere["axes"]
    a, b, c = points @ u, points @ v, points @ n
    return np.stack(
        [
            0.5 + 0.15 * np.sin(k * a + ph) + 0.15 * np.cos(k * b + 2 * ph) + 0.1 * np.sin(k * c)
            for ph in (0.3, 1.7, 4.1)
        ]
    )


def _sphere(world_from_ref: np.ndarray, distance: float, radius: float, k: float) -> dict:
    axes = (
        world_from_ref[:3, :3]
        @ np.array([[0.8, 0.6, 0.0], [-0.36, 0.48, 0.8], [0.48, -0.64, 0.6]]).T
    )
    return {
        "centre": world_from_ref[:3, :3] @ np.array([0.0, 0.0, distance]) + world_from_ref[:3, 3],
        "radius": radius,
        "k": k,
        "axes": axes.T,
    }


@given(rig=batched_rigs(num_views=3, height=H, width=W), size=st.floats(0.6, 0.9))
def test_warp_at_the_sphere_depth_reproduces_the_reference(rig, size) -> None:
    for stride, (worst, mean, seen) in warp_errors(rig, size).items():
        assert seen >= 20, f"stride {stride}: the sources see only {seen} pixels of the sphere"
        assert worst < MAX_ERROR and mean < MEAN_ERROR, (
            f"stride {stride}: the warp at the sphere's depth misses the reference texture by "
            f"{worst:.3f} at the 99th percentile and {mean:.4f} on average (tolerances "
            f"{MAX_ERROR}, {MEAN_ERROR})"
        )


def warp_errors(rig: dict, size: float) -> dict[int, tuple[float, float, int]]:
    """Per stride: the 99th percentile and mean error where a source sees the sphere
    properly, and the number of such (sample, source, pixel)s.

    ``size``: the sphere's angular radius as a fraction of the reference's half-height.
    """
    V = rig["K"].shape[1]
    K, E = rig["K"].numpy(), rig["cam_from_world"].numpy()

    def render(b: int, stride: int, shape: tuple[int, int]) -> tuple:
        images = np.zeros((V, 3, *shape))
        valid = np.zeros((V - 1, *shape), dtype=bool)
        distance = float(rig["distance"][b])
        focal = min(K[b, :, 0, 0].min(), K[b, :, 1, 1].min()) / stride
        radius = distance * math.sin(math.atan(size * (H / 2) / K[b, 0, 1, 1]))
        k = 2 * math.pi * focal / (WAVELENGTH * distance)
        sphere = _sphere(np.linalg.inv(E[b, 0]), distance, radius, k)
        casts = []
        for v in range(V):
            Kv = K[b, v].copy()
            Kv[:2] /= stride
            cast = _cast(Kv, E[b, v], shape, sphere)
            tex = _texture(np.nan_to_num(cast["points"]), sphere).reshape(3, *shape)
            images[v] = np.where(cast["hit"], tex, 0.0)
            casts.append((Kv, cast))
        ref = casts[0][1]
        ref_depth = np.where(ref["hit"], ref["depth"], distance)
        points = np.nan_to_num(ref["points"])
        for s in range(1, V):
            Kv, src = casts[s]
            eye = -E[b, s, :3, :3].T @ E[b, s, :3, 3]
            normal = (points - sphere["centre"]) / radius
            to_eye = eye - points
            facing = (normal * to_eye).sum(1) / np.linalg.norm(to_eye, axis=1)
            cam = E[b, s, :3, :3] @ points.T + E[b, s, :3, 3:]
            with np.errstate(divide="ignore", invalid="ignore"):
                uv = (Kv @ cam)[:2] / (Kv @ cam)[2]
            # a point behind or in the source's plane is outside it
            uv = np.where(np.isfinite(uv) & (cam[2] > 0), uv, -1.0)
            x0, y0 = np.floor(uv[0]).astype(int), np.floor(uv[1]).astype(int)
            inside = (x0 >= 0) & (x0 + 1 < shape[1]) & (y0 >= 0) & (y0 + 1 < shape[0])
            xs, ys = np.clip(x0, 0, shape[1] - 2), np.clip(y0, 0, shape[0] - 2)
            on = src["hit"]
            corners = on[ys, xs] & on[ys, xs + 1] & on[ys + 1, xs] & on[ys + 1, xs + 1]
            ok = (
                ref["hit"].ravel()
                & (ref["cosine"] > MIN_COSINE)
                & (facing > MIN_COSINE)
                & inside
                & corners
            )
            valid[s - 1] = ok.reshape(shape)
        return images, ref_depth, valid

    errors = {}
    for stride, (error, valid) in stage_warp_errors(rig, rig["K"], (H, W), render).items():
        seen = int(valid.sum())
        errors[stride] = (
            float(np.percentile(error[valid], 99)) if seen else math.inf,
            float(error[valid].mean()) if seen else math.inf,
            seen,
        )
    return errors
