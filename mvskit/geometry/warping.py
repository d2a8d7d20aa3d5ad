"""Plane-sweep warping: the one place where source features are resampled.

For a reference pixel ``(x, y)`` (integer = pixel centre) and a hypothesis depth ``z``, the
source pixel is ``p = R (x, y, 1)^T z + t`` divided by its third component, with
``[R | t]`` the top of ``proj_src_from_ref`` (see
:attr:`mvskit.kernel.records.StageContext.proj_src_from_ref`). Exact zeros of the third component
are replaced by ``1e-9``; points behind the source are not masked (the official cascade
implementations behave the same way). Coordinates are normalised with the
``align_corners=True`` convention, ``u_n = u / ((W - 1) / 2) - 1``, and ``grid_sample`` is
called with ``align_corners=True``, bilinear, zero padding: samples outside the source are 0.

Under autograd the sampling is torch's ``grid_sample`` forward with a backward of its own
(:func:`sample_grad_input`): the grid carries no gradient, so only the input's is
formed, by a compiled loop that works out each output sample's corners and weights once
and scatters every channel's gradient into its plane, one block of samples at a time
(the planes stay in cache). It is the transposed bilinear sampling with torch's weights;
the sums run in another order, so the gradient differs from torch's in rounding only.
"""

from __future__ import annotations

from typing import Any, cast

import torch
import torch.nn.functional as F
from torch import Tensor
from torch.autograd.function import once_differentiable

from mvskit.geometry.camera import pixel_grid
from mvskit.utils.shapes import ShapeChecker
from mvskit.utils.threads import split_range


def source_pixels(proj_src_from_ref: Tensor, hypotheses: Tensor) -> Tensor:
    """Source pixel coordinates of every reference pixel at every hypothesis.

    Args:
        proj_src_from_ref: :math:`(B, S, 4, 4)`.
        hypotheses: :math:`(B, D, H, W)` depths in the reference camera.

    Returns:
        :math:`(B, S, D, H W, 2)` pixel coordinates ``(u, v)`` in the source.
    """
    chk = ShapeChecker()
    chk.check(proj_src_from_ref, "proj_src_from_ref", ("B", "S", 4, 4))
    chk.check(hypotheses, "hypotheses", ("B", "D", "H", "W"))
    B, D, H, W = hypotheses.shape
    S = chk["S"]
    rot = proj_src_from_ref[..., :3, :3]
    trans = proj_src_from_ref[..., :3, 3:4]
    xyz = pixel_grid(H, W, dtype=hypotheses.dtype, device=hypotheses.device)
    rot_xyz = torch.matmul(rot, xyz)  # (B, S, 3, HW)
    rot_depth_xyz = rot_xyz.unsqueeze(3) * hypotheses.reshape(B, 1, 1, D, H * W)
    proj_xyz = rot_depth_xyz + trans.reshape(B, S, 3, 1, 1)  # (B, S, 3, D, HW)
    z = proj_xyz[:, :, 2:3]
    z = torch.where(z == 0, torch.full_like(z, 1e-9), z)
    proj_xy = proj_xyz[:, :, :2] / z  # (B, S, 2, D, HW)
    return proj_xy.permute(0, 1, 3, 4, 2)


def normalise_pixels(pixels: Tensor, height: int, width: int) -> Tensor:
    """``align_corners=True`` normalisation of pixel coordinates :math:`(..., 2)`."""
    u = pixels[..., 0] / ((width - 1) / 2) - 1
    v = pixels[..., 1] / ((height - 1) / 2) - 1
    return torch.stack((u, v), dim=-1)


def sampling_grid(
    proj_src_from_ref: Tensor, hypotheses: Tensor, src_size: tuple[int, int]
) -> Tensor:
    """Normalised ``grid_sample`` grid :math:`(B, S, D, H, W, 2)` for a source of size
    ``src_size = (H_src, W_src)``."""
    B, D, H, W = hypotheses.shape
    pix = source_pixels(proj_src_from_ref, hypotheses)
    grid = normalise_pixels(pix, src_size[0], src_size[1])
    return grid.reshape(B, -1, D, H, W, 2)


def plane_sweep(src_features: Tensor, proj_src_from_ref: Tensor, hypotheses: Tensor) -> Tensor:
    """Warps every source feature map onto every hypothesis plane of the reference.

    All sources are resampled in one ``grid_sample`` call. The geometry carries no gradient;
    gradients reach ``src_features`` only.

    Args:
        src_features: :math:`(B, S, C, H_{src}, W_{src})`.
        proj_src_from_ref: :math:`(B, S, 4, 4)`.
        hypotheses: :math:`(B, D, H, W)` reference depths.

    Returns:
        :math:`(B, S, C, D, H, W)` warped source features.
    """
    chk = ShapeChecker()
    chk.check(src_features, "src_features", ("B", "S", "C", "Hs", "Ws"))
    chk.check(proj_src_from_ref, "proj_src_from_ref", ("B", "S", 4, 4))
    chk.check(hypotheses, "hypotheses", ("B", "D", "H", "W"))
    B, S, C, Hs, Ws = src_features.shape
    _, D, H, W = hypotheses.shape
    # geometry and sampling at float32 at least: a bf16/fp16 grid is off by pixels
    work = torch.promote_types(src_features.dtype, torch.float32)
    src_features = src_features.to(work)
    with torch.no_grad():
        grid = sampling_grid(proj_src_from_ref.to(work), hypotheses.to(work), (Hs, Ws))
    # without autograd, channel groups of a source sampled as separate batch items
    # (same grid, same values): grid_sample's CPU kernel is parallel over batch items
    # only, and narrower items run faster
    k = 1 if torch.is_grad_enabled() else channel_split(B * S, C, torch.get_num_threads())
    N = B * S
    warped = sample(
        src_features.reshape(N * k, C // k, Hs, Ws),
        grid.reshape(N, 1, D * H, W, 2).expand(N, k, D * H, W, 2).reshape(N * k, D * H, W, 2),
    )
    return warped.reshape(B, S, C, D, H, W)


#: whether :func:`sample` differentiates with :func:`sample_grad_input` (``False``:
#: torch's own ``grid_sample`` backward, for comparisons)
SCATTER_BACKWARD = True


def sample_grad_input(grad: Tensor, grid: Tensor, size: tuple[int, ...]) -> Tensor:
    """The gradient of ``F.grid_sample(x, grid, "bilinear", "zeros", align_corners=True)``
    with respect to ``x`` of shape ``size`` :math:`(N, C, H_{src}, W_{src})`, from that of
    its output ``grad`` :math:`(N, C, H, W)` (``grid`` :math:`(N, H, W, 2)`): a compiled
    loop, parallel over the batch items on torch's thread count. CPU, float32 and float64."""
    from mvskit.geometry import _sample_kernel  # lazy: numba, where a backward runs

    N, C = size[0], size[1]
    if grad.dtype not in (torch.float32, torch.float64) or grad.device.type != "cpu":
        raise ValueError(
            f"sample_grad_input runs on CPU float32 or float64 gradients, got {grad.dtype} "
            f"on {grad.device}"
        )
    out = torch.zeros(size, dtype=grad.dtype)
    g = grad.detach().contiguous().view(N, C, -1).numpy()
    pts = grid.detach().to(grad.dtype).contiguous().view(N, -1, 2).numpy()
    dst = out.numpy()
    split_range(lambda n0, n1: _sample_kernel.scatter_grad_input(g, pts, dst, n0, n1), N)
    return out


class _Sample(torch.autograd.Function):
    @staticmethod
    def forward(ctx: Any, x: Tensor, grid: Tensor) -> Tensor:
        ctx.save_for_backward(grid)
        ctx.size = tuple(x.shape)
        return F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=True)

    @staticmethod
    @once_differentiable  # a gradient of the gradient raises instead of reading as zero
    def backward(ctx: Any, grad: Tensor) -> tuple[Tensor, None]:
        (grid,) = ctx.saved_tensors
        return sample_grad_input(grad, grid, ctx.size), None


def sample(x: Tensor, grid: Tensor) -> Tensor:
    """``F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros",
    align_corners=True)`` of maps :math:`(N, C, H_{src}, W_{src})` at a grid
    :math:`(N, H, W, 2)` that carries no gradient; under autograd, on CPU float32 and
    float64 maps, differentiated by :func:`sample_grad_input`."""
    if (
        SCATTER_BACKWARD
        and torch.is_grad_enabled()
        and x.requires_grad
        and not grid.requires_grad
        and x.device.type == "cpu"
        and x.dtype in (torch.float32, torch.float64)
        and grid.dtype == x.dtype
        and not torch.compiler.is_compiling()
        and not torch.jit.is_scripting()
    ):
        return cast(Tensor, _Sample.apply(x, grid))
    return F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=True)


#: channels per sampled item below which :func:`channel_split` does not split further
MIN_SPLIT_CHANNELS = 2


def channel_split(items: int, channels: int, threads: int) -> int:
    """Into how many channel groups :func:`plane_sweep` samples each of ``items`` source
    maps of ``channels`` channels without autograd: groups of 8 channels where the map
    has more (faster on one CPU thread, measured at 16-64 channels), then halved while
    there are fewer items than threads and the groups keep at least
    :data:`MIN_SPLIT_CHANNELS` channels (on 2 threads, a 512x640 map of 8 channels
    sampled 1.4x faster as two items of 4)."""
    k = channels // 8 if channels > 8 and channels % 8 == 0 else 1
    while items * k < threads and (channels // k) % 2 == 0 and channels // k > MIN_SPLIT_CHANNELS:
        k *= 2
    return k


def homography(
    K_ref: Tensor, K_src: Tensor, src_from_ref: Tensor, normal: Tensor, distance: Tensor
) -> Tensor:
    """Plane-induced homography ``K_src (R - t n^T / d) K_ref^{-1}``.

    The plane is ``n^T X + d = 0`` in reference camera coordinates (Hartley and Zisserman's
    convention), so the fronto-parallel plane at depth ``z`` has ``n = (0, 0, 1)``,
    ``d = -z``.

    Args:
        K_ref, K_src: :math:`(..., 3, 3)`.
        src_from_ref: :math:`(..., 4, 4)`.
        normal: :math:`(..., 3)`.
        distance: :math:`(...)`.

    Returns:
        :math:`(..., 3, 3)` mapping homogeneous reference pixels to source pixels.
    """
    R = src_from_ref[..., :3, :3]
    t = src_from_ref[..., :3, 3]
    # On the plane -n^T X / d = 1, so X_src = R X + t = (R - t n^T / d) X.
    H = R - t.unsqueeze(-1) * normal.unsqueeze(-2) / distance[..., None, None]
    return K_src @ H @ torch.inverse(K_ref)
