"""Property tests of the shared geometry: plane sweep, projection, hypotheses.

Every test draws a batch of two or three samples with their own cameras, depth ranges and
data, checks every sample against an expected value computed independently (numpy, closed
form), and checks that each sample's result equals that sample run alone, in either order
(:func:`mvskit.testing.batches.assert_samples_independent`).
"""

from __future__ import annotations

import numpy as np
import torch
from hypothesis import given
from hypothesis import strategies as st

from mvskit.geometry import (
    back_project,
    homography,
    plane_sweep,
    project,
    projection_matrix,
    relative_projection,
    source_pixels,
)
from mvskit.geometry.hypotheses import inverse_uniform, linear_uniform
from mvskit.testing.batches import assert_samples_independent
from mvskit.testing.strategies import batched_rigs, similarities, transform_cameras

H, W = 12, 16


def _proj(K: torch.Tensor, E: torch.Tensor) -> torch.Tensor:
    """``proj_src_from_ref`` :math:`(B, S, 4, 4)` of rigs :math:`(B, V, ...)`."""
    P = projection_matrix(K, E)
    return relative_projection(P[:, :1], P[:, 1:])


def _pixels_numpy(K_ref, K_src, E_ref, E_src, depth):
    """Source pixels :math:`(HW, 2)` of the reference pixels at z-depth ``depth``
    (:math:`(HW,)`), by back-projecting and projecting in numpy."""
    y, x = np.meshgrid(np.arange(H, dtype=float), np.arange(W, dtype=float), indexing="ij")
    pix = np.stack([x.ravel(), y.ravel(), np.ones(H * W)])
    cam = np.linalg.solve(K_ref, pix) * depth
    world = np.linalg.solve(E_ref, np.vstack([cam, np.ones(H * W)]))
    src = K_src @ (E_src @ world)[:3]
    return (src[:2] / src[2]).T


@given(rig=batched_rigs(num_views=2, height=H, width=W), channels=st.integers(1, 4))
def test_identical_cameras_give_the_identity_warp(rig, channels) -> None:
    B = rig["K"].shape[0]
    K = rig["K"][:, :1].repeat(1, 2, 1, 1)
    E = rig["cam_from_world"][:, :1].repeat(1, 2, 1, 1)
    gen = torch.Generator().manual_seed(channels)
    feats = torch.randn(B, 1, channels, H, W, dtype=torch.float64, generator=gen)
    steps = torch.tensor([1.0, 1.3, 2.0], dtype=torch.float64).view(1, 3, 1, 1)
    hyp = rig["distance"].view(B, 1, 1, 1) * steps.expand(B, 3, H, W)
    warped = assert_samples_independent(
        lambda f, k, e, h: plane_sweep(f, _proj(k, e), h), [feats, K, E, hyp]
    )
    for d in range(3):
        torch.testing.assert_close(warped[:, 0, :, d], feats[:, 0], atol=1e-9, rtol=1e-9)


@given(rig=batched_rigs(num_views=3, height=H, width=W), factor=st.floats(0.7, 1.5))
def test_source_pixels_equal_numpy_back_projection_and_projection(rig, factor) -> None:
    B = rig["K"].shape[0]
    gen = torch.Generator().manual_seed(B)
    # a different depth at every pixel and sample, near the sample's look-at distance
    depth = rig["distance"].view(B, 1, 1, 1) * factor
    depth = depth * (1 + 0.2 * torch.rand(B, 1, H, W, dtype=torch.float64, generator=gen))
    pix = assert_samples_independent(
        lambda k, e, h: source_pixels(_proj(k, e), h),
        [rig["K"], rig["cam_from_world"], depth],
        rtol=1e-10,
        atol=1e-8,
    )
    K, E = rig["K"].numpy(), rig["cam_from_world"].numpy()
    for b in range(B):
        for s in range(2):
            want = _pixels_numpy(
                K[b, 0], K[b, s + 1], E[b, 0], E[b, s + 1], depth[b, 0].numpy().ravel()
            )
            np.testing.assert_allclose(pix[b, s, 0].numpy(), want, rtol=1e-7, atol=1e-6)


@given(
    rig=batched_rigs(num_views=2, height=H, width=W),
    tilts=st.lists(st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)), min_size=3, max_size=3),
)
def test_homography_equals_the_closed_form(rig, tilts) -> None:
    B = rig["K"].shape[0]
    E = rig["cam_from_world"].numpy()
    src_from_ref = torch.from_numpy(E[:, 1] @ np.linalg.inv(E[:, 0]))
    # planes n^T X + d = 0 through the look-at point, tilted, one per sample
    n = np.array([[a, b, 1.0] for a, b in tilts[:B]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    d = -n[:, 2] * rig["distance"].numpy()
    Hm = assert_samples_independent(
        homography,
        [rig["K"][:, 0], rig["K"][:, 1], src_from_ref, torch.from_numpy(n), torch.from_numpy(d)],
    )
    K = rig["K"].numpy()
    for b in range(B):
        R, t = src_from_ref[b, :3, :3].numpy(), src_from_ref[b, :3, 3].numpy()
        want = K[b, 1] @ (R - np.outer(t, n[b]) / d[b]) @ np.linalg.inv(K[b, 0])
        np.testing.assert_allclose(Hm[b].numpy(), want, rtol=1e-10, atol=1e-10 * abs(want).max())
        # and it maps a reference pixel to where its point on the plane projects
        x = np.array([3.0, 5.0, 1.0])
        ray = np.linalg.solve(K[b, 0], x)
        X = ray * (-d[b] / (n[b] @ ray))
        p = K[b, 1] @ (R @ X + t)
        q = Hm[b].numpy() @ x
        np.testing.assert_allclose(q[:2] / q[2], p[:2] / p[2], rtol=1e-9, atol=1e-7)


@given(rig=batched_rigs(num_views=2, height=H, width=W), spread=st.floats(0.01, 0.8))
def test_back_project_then_project_round_trip(rig, spread) -> None:
    B = rig["K"].shape[0]
    gen = torch.Generator().manual_seed(B)
    near = rig["depth_range"][:, :1, None]
    depth = near * (1 + spread * torch.rand(B, H, W, dtype=torch.float64, generator=gen))
    K, E = rig["K"][:, 0], rig["cam_from_world"][:, 0]
    points = assert_samples_independent(back_project, [depth, K, E])
    # the world points, independently: the camera centre plus the ray scaled to z-depth
    Kn, En = K.numpy(), E.numpy()
    y, x = np.meshgrid(np.arange(H, dtype=float), np.arange(W, dtype=float), indexing="ij")
    pix = np.stack([x.ravel(), y.ravel(), np.ones(H * W)])
    for b in range(B):
        cam = np.linalg.solve(Kn[b], pix) * depth[b].numpy().ravel()
        world = np.linalg.solve(En[b], np.vstack([cam, np.ones(H * W)]))[:3].T
        np.testing.assert_allclose(points[b].reshape(-1, 3).numpy(), world, rtol=1e-9, atol=1e-7)
    pixels, z = assert_samples_independent(
        project, [points.reshape(B, -1, 3), K, E], rtol=1e-9, atol=1e-7
    )
    want = torch.from_numpy(pix[:2].T).expand(B, -1, -1)
    torch.testing.assert_close(pixels, want, rtol=1e-9, atol=1e-7)
    torch.testing.assert_close(z, depth.reshape(B, -1), rtol=1e-10, atol=1e-8)


@given(
    rig=batched_rigs(num_views=3, height=H, width=W),
    sims=st.lists(similarities(), min_size=3, max_size=3),
)
def test_warp_is_invariant_to_a_similarity_of_the_scene(rig, sims) -> None:
    B = rig["K"].shape[0]
    E = rig["cam_from_world"]
    moved = torch.stack([transform_cameras(E[b], *sims[b]) for b in range(B)])
    scale = torch.tensor([sims[b][1] for b in range(B)], dtype=torch.float64).view(B, 1, 1, 1)
    steps = torch.tensor([1.0, 1.25], dtype=torch.float64).view(1, 2, 1, 1)
    hyp = rig["distance"].view(B, 1, 1, 1) * steps.expand(B, 2, H, W)
    fn = lambda k, e, h: source_pixels(_proj(k, e), h)  # noqa: E731
    before = fn(rig["K"], E, hyp)
    after = assert_samples_independent(fn, [rig["K"], moved, hyp * scale], rtol=1e-9, atol=1e-7)
    torch.testing.assert_close(after, before, rtol=1e-6, atol=1e-5)


@given(
    ranges=st.lists(
        st.tuples(st.floats(1.0, 1000.0), st.floats(1.01, 20.0)), min_size=2, max_size=3
    ),
    num=st.integers(2, 64),
)
def test_first_stage_hypotheses_are_exact(ranges, num) -> None:
    near = torch.tensor([n for n, _ in ranges], dtype=torch.float64)
    far = torch.tensor([n * r for n, r in ranges], dtype=torch.float64)
    inv = assert_samples_independent(lambda n, f: inverse_uniform(n, f, num, (2, 3)), [near, far])
    lin = assert_samples_independent(lambda n, f: linear_uniform(n, f, num, (2, 3)), [near, far])
    t = np.arange(num) / (num - 1)
    for b, (n, r) in enumerate(ranges):
        f = n * r
        # uniform in 1/d from 1/far (index 0) to 1/near; uniform in d from near to far
        want_inv = 1.0 / (1.0 / f + (1.0 / n - 1.0 / f) * t)
        want_lin = n + (f - n) * t
        for hyp, want in ((inv, want_inv), (lin, want_lin)):
            got = hyp[b].numpy()
            np.testing.assert_allclose(
                got, np.broadcast_to(want[:, None, None], got.shape), rtol=1e-12
            )
        # the extreme planes are the bounds themselves, to rounding
        ends = [inv[b, 0, 0, 0], inv[b, -1, 0, 0], lin[b, 0, 0, 0], lin[b, -1, 0, 0]]
        np.testing.assert_allclose([e.item() for e in ends], [f, n, n, f], rtol=1e-14, atol=0)
        assert (inv[b, 1:] < inv[b, :-1]).all() and (lin[b, 1:] > lin[b, :-1]).all()
