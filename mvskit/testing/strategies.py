"""Hypothesis strategies for cameras, rigs and similarity transforms.

Everything is built from bounded floats drawn by hypothesis (rotations from normalised
quaternions), never from a global random generator, so failures shrink and replay.
Tensors are float64 unless stated.
"""

from __future__ import annotations

import math

import torch
from hypothesis import strategies as st

from mvskit.geometry.camera import invert_rigid


def quaternion_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """Unit quaternion ``(w, x, y, z)`` :math:`(..., 4)` -> rotation :math:`(..., 3, 3)`."""
    q = q / q.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    return torch.stack(
        [
            1 - 2 * (y * y + z * z),
            2 * (x * y - z * w),
            2 * (x * z + y * w),
            2 * (x * y + z * w),
            1 - 2 * (x * x + z * z),
            2 * (y * z - x * w),
            2 * (x * z - y * w),
            2 * (y * z + x * w),
            1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    ).reshape(*q.shape[:-1], 3, 3)


@st.composite
def rotations(draw: st.DrawFn, max_angle: float | None = None) -> torch.Tensor:
    """A rotation matrix :math:`(3, 3)`; with ``max_angle`` (radians), at most that far
    from the identity."""
    if max_angle is None:
        comps = draw(
            st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
                lambda v: sum(c * c for c in v) > 1e-2
            )
        )
        return quaternion_to_matrix(torch.tensor(comps, dtype=torch.float64))
    axis = draw(
        st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(
            lambda v: sum(c * c for c in v) > 1e-2
        )
    )
    angle = draw(st.floats(-max_angle, max_angle))
    a = torch.tensor(axis, dtype=torch.float64)
    a = a / a.norm()
    q = torch.cat(
        [torch.tensor([math.cos(angle / 2)], dtype=torch.float64), a * math.sin(angle / 2)]
    )
    return quaternion_to_matrix(q)


@st.composite
def intrinsics(draw: st.DrawFn, height: int, width: int) -> torch.Tensor:
    """Pinhole ``K`` :math:`(3, 3)` for an image of ``height x width`` pixels."""
    f = draw(st.floats(0.6, 2.0)) * max(height, width)
    aspect = draw(st.floats(0.85, 1.15))
    cx = draw(st.floats(0.35, 0.65)) * (width - 1)
    cy = draw(st.floats(0.35, 0.65)) * (height - 1)
    return torch.tensor([[f, 0.0, cx], [0.0, f * aspect, cy], [0.0, 0.0, 1.0]], dtype=torch.float64)


def rigid(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    T = torch.eye(4, dtype=R.dtype)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


@st.composite
def rigs(
    draw: st.DrawFn,
    num_views: int = 3,
    height: int = 24,
    width: int = 32,
    distance: tuple[float, float] = (400.0, 900.0),
) -> dict[str, torch.Tensor]:
    """A reference and ``num_views - 1`` sources looking at a common point.

    Returns a dict with ``K`` :math:`(V, 3, 3)`, ``cam_from_world`` :math:`(V, 4, 4)` and
    ``depth_range`` :math:`(2,)` bracketing the look-at point. The world frame is an
    arbitrary rigid transform of the reference camera.
    """
    d = draw(st.floats(*distance))
    world_from_ref = rigid(
        draw(rotations()),
        torch.tensor(
            draw(st.lists(st.floats(-500, 500), min_size=3, max_size=3)), dtype=torch.float64
        ),
    )
    target_ref = torch.tensor([0.0, 0.0, d], dtype=torch.float64)
    poses, Ks = [], []
    for v in range(num_views):
        K = draw(intrinsics(height, width))
        if v == 0:
            ref_from_cam = torch.eye(4, dtype=torch.float64)
        else:
            # orbit the target: rotate about an axis through it by a small angle
            R = draw(rotations(max_angle=math.radians(12)))
            centre = target_ref - R @ target_ref
            ref_from_cam = rigid(R, centre)
        cam_from_world = invert_rigid(world_from_ref @ ref_from_cam)
        poses.append(cam_from_world)
        Ks.append(K)
    return {
        "K": torch.stack(Ks),
        "cam_from_world": torch.stack(poses),
        "depth_range": torch.tensor([0.6 * d, 1.6 * d], dtype=torch.float64),
    }


@st.composite
def similarities(draw: st.DrawFn) -> tuple[torch.Tensor, float]:
    """A similarity ``X' = s R X + t`` as ``(4x4 rigid [R | t], s)``."""
    R = draw(rotations())
    t = torch.tensor(
        draw(st.lists(st.floats(-1000, 1000), min_size=3, max_size=3)), dtype=torch.float64
    )
    s = draw(st.floats(0.1, 10.0))
    return rigid(R, t), s


def transform_cameras(
    cam_from_world: torch.Tensor, world2_from_world: torch.Tensor, scale: float
) -> torch.Tensor:
    """Cameras of a scene moved by the similarity ``X' = s R X + t``.

    With ``x = R_c X + t_c`` before, the camera ``[R_c R^T | s t_c - R_c R^T t]`` sees the
    moved scene with the same pixels and every depth multiplied by ``s``.
    """
    R = world2_from_world[:3, :3]
    t = world2_from_world[:3, 3]
    out = cam_from_world.clone()
    R_new = cam_from_world[..., :3, :3] @ R.transpose(0, 1)
    out[..., :3, :3] = R_new
    out[..., :3, 3] = scale * cam_from_world[..., :3, 3] - R_new @ t
    return out
