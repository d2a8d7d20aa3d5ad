"""Property tests: every writer's output reads back to the same values."""

from __future__ import annotations

import numpy as np
import torch
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from mvskit.colmap.model import qvec_to_rotmat, rotmat_to_qvec
from mvskit.data import Resize
from mvskit.geometry.camera import scale_intrinsics
from mvskit.io import decode_pfm, encode_pfm, parse_cam, parse_pair
from mvskit.io.cam import format_cam
from mvskit.io.pair import format_pair
from mvskit.testing.strategies import rotations

finite = st.floats(-1e4, 1e4, allow_nan=False, width=64)


@given(
    rotations(),
    st.lists(finite, min_size=3, max_size=3),
    st.floats(10, 5000),
    st.floats(10, 5000),
    st.floats(-500, 2000),
    st.floats(-500, 2000),
    st.floats(0.01, 1000),
    st.floats(1e-3, 10),
)
def test_camera_text_round_trip(
    R: torch.Tensor,
    t: list[float],
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    dmin: float,
    step: float,
) -> None:
    E = np.eye(4)
    E[:3, :3], E[:3, 3] = R.numpy(), t
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    cam = parse_cam(format_cam(K, E, dmin, step, 192, dmin + 191 * step))
    np.testing.assert_array_equal(cam.K, K.astype(np.float32))
    np.testing.assert_array_equal(cam.cam_from_world, E.astype(np.float32))
    assert cam.depth_line == (dmin, step, 192.0, dmin + 191 * step)
    again = parse_cam(format_cam(cam.K, cam.cam_from_world, *cam.depth_line))
    np.testing.assert_array_equal(again.K, cam.K)


@given(
    hnp.arrays(
        np.float32,
        hnp.array_shapes(min_dims=2, max_dims=2, max_side=9),
        elements=st.floats(width=32, allow_nan=True, allow_infinity=True),
    )
)
def test_pfm_round_trip(arr: np.ndarray) -> None:
    np.testing.assert_array_equal(decode_pfm(encode_pfm(arr)), arr)


@given(st.lists(st.lists(st.integers(0, 60), max_size=6, unique=True), min_size=1, max_size=8))
def test_pair_round_trip(lists: list[list[int]]) -> None:
    pairs = [(100 + i, src) for i, src in enumerate(lists)]
    back = parse_pair(format_pair(pairs))
    assert [(p.ref, list(p.sources)) for p in back] == pairs


@given(rotations())
def test_quaternion_round_trip(R: torch.Tensor) -> None:
    q = rotmat_to_qvec(R.numpy())
    assert q[0] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-12
    np.testing.assert_allclose(qvec_to_rotmat(q), R.numpy(), atol=1e-12)


@given(
    st.integers(8, 300),
    st.integers(8, 300),
    st.integers(4, 300),
    st.integers(4, 300),
    st.booleans(),
)
def test_resize_plan_matches_scale_intrinsics(
    h: int, w: int, nh: int, nw: int, centred: bool
) -> None:
    K = np.array([[200.0, 0.0, w / 2], [0.0, 210.0, h / 2], [0.0, 0.0, 1.0]])
    plan = Resize.size(nh, nw, pixel_centres=centred).plan(h, w)
    assert plan.output == (nh, nw)
    want = scale_intrinsics(torch.from_numpy(K), nw / w, nh / h, pixel_centres=centred)
    np.testing.assert_allclose(plan.intrinsics(K), want.numpy(), rtol=1e-6, atol=1e-4)
