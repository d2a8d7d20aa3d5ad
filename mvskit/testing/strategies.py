"""Hypothesis strategies for cameras, rigs and similarity transforms.

Everything is built from bounded floats drawn by hypothesis (rotations from normalised
quaternions), never from a global random generator, so failures shrink and replay.
Tensors are float64 unless stated. Rigs are composed and inverted in closed form here
(``[R^T | -R^T t]``), not with :mod:`mvskit.geometry`, so tests of the geometry do not
build their inputs with the code under test.
"""

from __future__ import annotations

import math

import torch
from hypothesis import strategies as st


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
def rotations(
    draw: st.DrawFn, max_angle: float | None = None, min_angle: float = 0.0
) -> torch.Tensor:
    """A rotation matrix :math:`(3, 3)`; with ``max_angle`` (radians), between
    ``min_angle`` and ``max_angle`` from the identity."""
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
    angle = draw(st.floats(min_angle, max_angle)) * draw(st.sampled_from([1.0, -1.0]))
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
    """The 4x4 transform ``[R | t]``."""
    T = torch.eye(4, dtype=R.dtype)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def rigid_inverse(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """The inverse of ``[R | t]`` in closed form, ``[R^T | -R^T t]``."""
    return rigid(R.transpose(0, 1), -(R.transpose(0, 1) @ t))


@st.composite
def rigs(
    draw: st.DrawFn,
    num_views: int = 3,
    height: int = 24,
    width: int = 32,
    distance: tuple[float, float] = (400.0, 900.0),
    min_angle: float = math.radians(1.0),
) -> dict[str, torch.Tensor]:
    """A reference and ``num_views - 1`` sources looking at a common point.

    Returns a dict with ``K`` :math:`(V, 3, 3)`, ``cam_from_world`` :math:`(V, 4, 4)`,
    ``depth_range`` :math:`(2,)` bracketing the look-at point and ``distance`` (the
    look-at point's depth in the reference, a 0-d tensor). The world frame is an arbitrary
    rigid transform of the reference camera; each source orbits the look-at point by
    ``min_angle`` to 12 degrees about an axis through it.
    """
    d = draw(st.floats(*distance))
    R_w = draw(rotations())
    t_w = torch.tensor(
        draw(st.lists(st.floats(-500, 500), min_size=3, max_size=3)), dtype=torch.float64
    )
    target_ref = torch.tensor([0.0, 0.0, d], dtype=torch.float64)
    poses, Ks = [], []
    for v in range(num_views):
        K = draw(intrinsics(height, width))
        if v == 0:
            R, centre = torch.eye(3, dtype=torch.float64), torch.zeros(3, dtype=torch.float64)
        else:
            # orbit the target: rotate about an axis through it
            R = draw(rotations(max_angle=math.radians(12), min_angle=min_angle))
            centre = target_ref - R @ target_ref
        # world_from_cam = [R_w R | R_w centre + t_w], inverted in closed form
        poses.append(rigid_inverse(R_w @ R, R_w @ centre + t_w))
        Ks.append(K)
    return {
        "K": torch.stack(Ks),
        "cam_from_world": torch.stack(poses),
        "depth_range": torch.tensor([0.6 * d, 1.6 * d], dtype=torch.float64),
        "distance": torch.tensor(d, dtype=torch.float64),
    }


@st.composite
def batched_rigs(
    draw: st.DrawFn,
    batch_size: tuple[int, int] = (2, 3),
    num_views: int = 3,
    height: int = 24,
    width: int = 32,
    distance: tuple[float, float] = (400.0, 900.0),
) -> dict[str, torch.Tensor]:
    """``B`` independent :func:`rigs` (``batch_size`` bounds B), stacked: ``K``
    :math:`(B, V, 3, 3)`, ``cam_from_world`` :math:`(B, V, 4, 4)`, ``depth_range``
    :math:`(B, 2)`, ``distance`` :math:`(B,)`.

    Sample ``b``'s look-at distance is drawn from ``distance`` scaled by ``1.3^b``, so no
    two samples share their cameras or their depth range (a computation that used one
    sample's cameras or range for the whole batch changes every other sample's result).
    """
    B = draw(st.integers(*batch_size))
    samples = [
        draw(
            rigs(
                num_views,
                height,
                width,
                (distance[0] * 1.3**b, distance[1] * 1.3**b),
            )
        )
        for b in range(B)
    ]
    return {k: torch.stack([r[k] for r in samples]) for k in samples[0]}


def sample(rig: dict[str, torch.Tensor], b: int) -> dict[str, torch.Tensor]:
    """Sample ``b`` of a :func:`batched_rigs` draw, as a batch of one."""
    return {k: v[b : b + 1] for k, v in rig.items()}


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
