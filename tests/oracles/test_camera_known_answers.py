"""Known answers of the pinhole-camera helpers, written out by hand or computed with numpy.

Batches hold two cameras that differ in every entry, so an operation applied to the wrong
row, column or sample changes a number below.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch

from mvskit.geometry import (
    back_project,
    crop_intrinsics,
    invert_rigid,
    pixel_grid,
    project,
    projection_matrix,
    relative_pose,
    scale_intrinsics,
)
from mvskit.testing.strategies import quaternion_to_matrix, rigid
from mvskit.utils.shapes import ShapeError

F64 = torch.float64
K2 = torch.tensor(
    [[[100.0, 0.5, 31.5], [0.0, 110.0, 23.5], [0.0, 0.0, 1.0]],
     [[200.0, 0.0, 63.0], [0.0, 190.0, 47.0], [0.0, 0.0, 1.0]]],
    dtype=F64,
)  # fmt: skip


def _poses() -> torch.Tensor:
    """Two cam_from_world transforms :math:`(2, 4, 4)` with rotation and translation."""
    q = torch.tensor([[0.9, 0.1, -0.3, 0.2], [0.7, -0.4, 0.2, 0.5]], dtype=F64)
    R = quaternion_to_matrix(q)
    t = torch.tensor([[10.0, -20.0, 30.0], [-5.0, 15.0, 400.0]], dtype=F64)
    return torch.stack([rigid(R[b], t[b]) for b in range(2)])


def test_scaling_intrinsics_scales_rows_zero_and_one() -> None:
    got = scale_intrinsics(K2, 0.5, 0.25)
    want = K2.clone()
    want[:, 0] *= 0.5
    want[:, 1] *= 0.25
    torch.testing.assert_close(got, want, rtol=0, atol=0)
    torch.testing.assert_close(scale_intrinsics(K2, 0.5), scale_intrinsics(K2, 0.5, 0.5))
    assert not torch.equal(got, K2)  # a copy: the input is unchanged
    assert K2[0, 0, 0] == 100.0


def test_scaling_with_pixel_centres_keeps_pixel_areas_aligned() -> None:
    """``x' = s (x + 0.5) - 0.5``: the principal point moves by ``0.5 s - 0.5``."""
    got = scale_intrinsics(K2, 0.5, 2.0, pixel_centres=True)
    want = np.array(
        [[[50.0, 0.25, 31.5 * 0.5 - 0.25], [0.0, 220.0, 23.5 * 2 + 0.5], [0.0, 0.0, 1.0]],
         [[100.0, 0.0, 63.0 * 0.5 - 0.25], [0.0, 380.0, 47.0 * 2 + 0.5], [0.0, 0.0, 1.0]]]
    )  # fmt: skip
    np.testing.assert_allclose(got.numpy(), want, rtol=0, atol=1e-12)


def test_cropping_moves_only_the_principal_point() -> None:
    got = crop_intrinsics(K2, 3.0, 7.0)
    want = K2.clone()
    want[:, 0, 2] -= 3.0
    want[:, 1, 2] -= 7.0
    torch.testing.assert_close(got, want, rtol=0, atol=0)
    assert K2[0, 0, 2] == 31.5


def test_projection_matrix_is_k_times_the_top_of_the_pose() -> None:
    E = _poses()
    got = projection_matrix(K2, E).numpy()
    for b in range(2):
        want = np.eye(4)
        want[:3, :4] = K2[b].numpy() @ E[b, :3, :4].numpy()
        np.testing.assert_allclose(got[b], want, rtol=1e-13, atol=1e-10)


def test_projection_matrix_names_a_wrong_shape() -> None:
    with pytest.raises(ShapeError, match=re.escape("cam_from_world: expected shape (2, 4, 4)")):
        projection_matrix(K2, torch.zeros(2, 3, 4, dtype=F64))
    with pytest.raises(ShapeError, match=re.escape("K: expected shape (2, 3, 3)")):
        projection_matrix(K2[:, :2], _poses())


def test_rigid_inverse_and_relative_pose_match_numpy() -> None:
    E = _poses()
    inv = invert_rigid(E).numpy()
    rel = relative_pose(E[:1], E[1:]).numpy()
    for b in range(2):
        np.testing.assert_allclose(inv[b], np.linalg.inv(E[b].numpy()), rtol=1e-12, atol=1e-12)
    want = E[1].numpy() @ np.linalg.inv(E[0].numpy())
    np.testing.assert_allclose(rel[0], want, rtol=1e-12, atol=1e-12)
    assert inv[:, 3].tolist() == [[0.0, 0.0, 0.0, 1.0]] * 2


def test_pixel_grid_is_row_major_with_x_fastest() -> None:
    grid = pixel_grid(2, 3, dtype=F64)
    want = [[0, 1, 2, 0, 1, 2], [0, 0, 0, 1, 1, 1], [1, 1, 1, 1, 1, 1]]
    assert grid.dtype == F64 and grid.tolist() == want


def test_back_projection_in_camera_coordinates() -> None:
    depth = torch.tensor([[[2.0, 4.0, 8.0], [1.0, 3.0, 5.0]]], dtype=F64).repeat(2, 1, 1)
    pts = back_project(depth, K2).numpy()
    for b in range(2):
        Kb = K2[b].numpy()
        for y in range(2):
            for x in range(3):
                z = float(depth[b, y, x])
                want = np.linalg.solve(Kb, [x * z, y * z, z])
                np.testing.assert_allclose(pts[b, y, x], want, rtol=1e-12, atol=1e-12)


def test_back_projection_names_a_wrong_shape() -> None:
    depth = torch.ones(2, 2, 3, dtype=F64)
    with pytest.raises(ShapeError, match=re.escape("K: expected shape (B, 3, 3)")):
        back_project(depth, K2[:, :2])
    with pytest.raises(ShapeError, match=re.escape("cam_from_world: expected shape (B, 4, 4)")):
        back_project(depth, K2, torch.zeros(2, 3, 4, dtype=F64))
    with pytest.raises(ShapeError, match=re.escape("depth: expected shape (B, H, W)")):
        back_project(depth[0], K2)


def test_projection_in_camera_coordinates_and_at_zero_depth() -> None:
    points = torch.tensor(
        [[[1.0, 2.0, 4.0], [0.5, -1.0, 0.0]], [[-2.0, 1.0, 8.0], [3.0, 3.0, 2.0]]], dtype=F64
    )
    pixels, z = project(points, K2)
    assert z.tolist() == [[4.0, 0.0], [8.0, 2.0]]
    for b in range(2):
        for n in range(2):
            X = points[b, n].numpy()
            uvw = K2[b].numpy() @ X
            w = uvw[2] if abs(uvw[2]) >= 1e-9 else 1e-9  # an exact zero is replaced by eps
            np.testing.assert_allclose(pixels[b, n].numpy(), uvw[:2] / w, rtol=1e-12)
    _, z_tiny = project(torch.tensor([[[1.0, 1.0, 1e-12]]], dtype=F64), K2[:1], eps=1e-6)
    far, _ = project(torch.tensor([[[1.0, 1.0, 1e-12]]], dtype=F64), K2[:1], eps=1e-6)
    np.testing.assert_allclose(far[0, 0].numpy(), (K2[0].numpy() @ [1.0, 1.0, 1e-12])[:2] / 1e-6)
    assert z_tiny.item() == 1e-12
    # a depth of exactly -eps is kept, sign and all (only |z| < eps is replaced)
    behind, _ = project(torch.tensor([[[1.0, 1.0, -1e-6]]], dtype=F64), K2[:1], eps=1e-6)
    want = (K2[0].numpy() @ [1.0, 1.0, -1e-6])[:2] / -1e-6
    np.testing.assert_allclose(behind[0, 0].numpy(), want, rtol=1e-12)


def test_projection_names_a_wrong_shape() -> None:
    with pytest.raises(ShapeError, match=re.escape("points: expected shape (B, N, 3)")):
        project(torch.zeros(2, 5, 2, dtype=F64), K2)
    with pytest.raises(ShapeError, match=re.escape("K: expected shape (B, 3, 3)")):
        project(torch.zeros(2, 5, 3, dtype=F64), K2[:1])
    with pytest.raises(ShapeError, match=re.escape("cam_from_world: expected shape (B, 4, 4)")):
        project(torch.zeros(2, 5, 3, dtype=F64), K2, torch.zeros(1, 4, 4, dtype=F64))
