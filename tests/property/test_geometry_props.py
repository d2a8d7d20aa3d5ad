"""Property tests of the shared geometry: plane sweep, projection, hypotheses."""

from __future__ import annotations

import torch
from hypothesis import given
from hypothesis import strategies as st

from mvskit.geometry import (
    back_project,
    homography,
    plane_sweep,
    project,
    projection_matrix,
    relative_pose,
    relative_projection,
    source_pixels,
)
from mvskit.geometry.hypotheses import inverse_uniform, linear_uniform
from mvskit.testing.strategies import rigs, similarities, transform_cameras

H, W = 12, 16


def _proj(rig: dict) -> torch.Tensor:
    P = projection_matrix(rig["K"], rig["cam_from_world"]).unsqueeze(0)
    return relative_projection(P[:, :1], P[:, 1:])


@given(
    rig=rigs(num_views=2, height=H, width=W), depth=st.floats(300, 1500), channels=st.integers(1, 5)
)
def test_identical_cameras_give_the_identity_warp(rig, depth, channels) -> None:
    K, E = rig["K"][:1].repeat(2, 1, 1), rig["cam_from_world"][:1].repeat(2, 1, 1)
    proj = relative_projection(*(p.unsqueeze(0) for p in torch.split(projection_matrix(K, E), 1)))
    feats = torch.randn(
        1, 1, channels, H, W, dtype=torch.float64, generator=torch.Generator().manual_seed(channels)
    )
    hyp = torch.full((1, 3, H, W), depth, dtype=torch.float64) * torch.tensor(
        [1.0, 1.3, 2.0], dtype=torch.float64
    ).view(1, 3, 1, 1)
    warped = plane_sweep(feats, proj, hyp)
    for d in range(3):
        torch.testing.assert_close(warped[0, 0, :, d], feats[0, 0], atol=1e-9, rtol=1e-9)


@given(rig=rigs(num_views=3, height=H, width=W), depth=st.floats(300, 1500))
def test_grid_equals_the_analytic_plane_homography(rig, depth) -> None:
    proj = _proj(rig)
    hyp = torch.full((1, 1, H, W), depth, dtype=torch.float64)
    pix = source_pixels(proj, hyp)[0, :, 0]  # (S, HW, 2)
    src_from_ref = relative_pose(rig["cam_from_world"][:1], rig["cam_from_world"][1:])
    normal = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64).expand(2, 3)
    Hm = homography(
        rig["K"][:1].expand(2, 3, 3),
        rig["K"][1:],
        src_from_ref,
        normal,
        torch.full((2,), -depth, dtype=torch.float64),
    )
    y, x = torch.meshgrid(
        torch.arange(H, dtype=torch.float64), torch.arange(W, dtype=torch.float64), indexing="ij"
    )
    ref = torch.stack([x.reshape(-1), y.reshape(-1), torch.ones(H * W, dtype=torch.float64)])
    mapped = Hm @ ref
    expected = (mapped[:, :2] / mapped[:, 2:]).transpose(1, 2)
    torch.testing.assert_close(pix, expected, rtol=1e-7, atol=1e-6)


@given(rig=rigs(num_views=2, height=H, width=W), near=st.floats(200, 600), extra=st.floats(10, 900))
def test_back_project_then_project_round_trip(rig, near, extra) -> None:
    gen = torch.Generator().manual_seed(int(near))
    depth = near + extra * torch.rand(1, H, W, dtype=torch.float64, generator=gen)
    K, E = rig["K"][:1], rig["cam_from_world"][:1]
    points = back_project(depth, K, E)
    pix, z = project(points.reshape(1, -1, 3), K, E)
    y, x = torch.meshgrid(
        torch.arange(H, dtype=torch.float64), torch.arange(W, dtype=torch.float64), indexing="ij"
    )
    torch.testing.assert_close(
        pix[0], torch.stack([x.reshape(-1), y.reshape(-1)], -1), rtol=1e-9, atol=1e-7
    )
    torch.testing.assert_close(z[0], depth.reshape(-1), rtol=1e-10, atol=1e-8)


@given(rig=rigs(num_views=3, height=H, width=W), sim=similarities(), depth=st.floats(300, 1500))
def test_warp_is_invariant_to_a_similarity_of_the_scene(rig, sim, depth) -> None:
    T, s = sim
    moved = dict(rig, cam_from_world=transform_cameras(rig["cam_from_world"], T, s))
    hyp = torch.full((1, 2, H, W), depth, dtype=torch.float64) * torch.tensor(
        [1.0, 1.25], dtype=torch.float64
    ).view(1, 2, 1, 1)
    before = source_pixels(_proj(rig), hyp)
    after = source_pixels(_proj(moved), hyp * s)
    torch.testing.assert_close(after, before, rtol=1e-6, atol=1e-5)


@given(near=st.floats(1.0, 1000.0), ratio=st.floats(1.01, 20.0), num=st.integers(2, 64))
def test_first_stage_hypotheses_are_monotonic_and_in_range(near, ratio, num) -> None:
    n = torch.tensor([near], dtype=torch.float64)
    f = n * ratio
    inv = inverse_uniform(n, f, num, (2, 3))
    lin = linear_uniform(n, f, num, (2, 3))
    assert (inv[:, 1:] < inv[:, :-1]).all() and (lin[:, 1:] > lin[:, :-1]).all()
    for hyp in (inv, lin):
        assert hyp.min() >= near * (1 - 1e-12) and hyp.max() <= near * ratio * (1 + 1e-12)
