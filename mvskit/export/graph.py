"""The tensor-in, tensor-out forward pass that exports: the signature, and the one
operation the exporters cannot translate.

:class:`ExportableNetwork` runs an assembled :class:`~mvskit.network.CascadeMVSNet` in eval
mode on plain tensors (no :class:`~mvskit.kernel.records.MVSBatch`), stage by stage with
the network's own :meth:`~mvskit.network.CascadeMVSNet.forward_stage`, and returns plain
tensors. It differs from ``CascadeMVSNet.forward`` in what a graph needs and nothing else:

- no padding: the image size must be a multiple of ``size_multiple`` (the runtime adapter
  pads, as the network does, before it calls the graph);
- the stage map sizes are computed from the input's symbolic shape (``(H + s - 1) // s``),
  so that the height and width stay dynamic in the exported graph;
- all views go through the feature extractor at once (exact in eval mode, where BatchNorm
  is a fixed affine map).

``torch.inverse`` (the plane sweep's ``P_src @ inverse(P_ref)``) has no ONNX operator; the
export traces under :class:`ExportRewrites`, which computes :func:`small_inverse` instead
(the closed-form, cofactor inverse of 4x4, 3x3 and 2x2 matrices, in float64), and
rewrites two complex-valued operations of GeoMVSNet's frequency filter likewise.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor, nn

from mvskit.geometry.camera import scale_intrinsics
from mvskit.geometry.heads import upsample_confidence
from mvskit.kernel.records import StageContext, StageOutput
from mvskit.network import CascadeMVSNet

#: Input names, in call order, with their shapes.
INPUTS = {
    "images": "(B, V, 3, H, W) float32 RGB in [0, 1]; view 0 is the reference",
    "intrinsics": "(B, V, 3, 3) float32 pixel intrinsics at the image resolution",
    "cam_from_world": "(B, V, 4, 4) float32 world-to-camera transforms (OpenCV axes)",
    "depth_range": "(B, 2) float32 [near, far] of the reference view",
}


def output_names(strides: list[int]) -> list[str]:
    """``depth``, ``confidence``, then ``depth_stage<s>`` and ``confidence_stage<s>`` of
    every stage but the last (whose depth is ``depth``), and ``confidence_stage<S>`` where
    the last stage is coarser than the image (else it is ``confidence``). A graph's
    outputs must be distinct tensors, so nothing is listed twice."""
    S = len(strides)
    names = ["depth", "confidence"]
    names += [f"{what}_stage{s + 1}" for s in range(S - 1) for what in ("depth", "confidence")]
    if strides[-1] != 1:
        names.append(f"confidence_stage{S}")
    return names


def describe_outputs(network: CascadeMVSNet) -> dict[str, str]:
    """What each output holds, with its shape in terms of the input size ``H x W``."""

    def shape(stride: int) -> str:
        return "(1, H, W)" if stride == 1 else f"(1, H/{stride}, W/{stride})"

    strides = network.strides
    what = {
        "depth": f"{shape(strides[-1])} float32 final depth (the last stage's)",
        "confidence": "(1, H, W) float32 final confidence, upsampled to the image",
    }
    for s, stride in enumerate(strides):
        what[f"depth_stage{s + 1}"] = f"{shape(stride)} float32 depth of stage {s + 1}"
        what[f"confidence_stage{s + 1}"] = f"{shape(stride)} float32 confidence of stage {s + 1}"
    return {name: what[name] for name in output_names(strides)}


class ExportableNetwork(nn.Module):
    """``forward(images, intrinsics, cam_from_world, depth_range)`` -> the outputs of
    :func:`output_names`, in that order, for an eval-mode network (see the module
    docstring)."""

    def __init__(self, network: CascadeMVSNet) -> None:
        super().__init__()
        self.net = network.eval()

    def forward(
        self, images: Tensor, intrinsics: Tensor, cam_from_world: Tensor, depth_range: Tensor
    ) -> tuple[Tensor, ...]:
        net = self.net
        B, V, _, H, W = images.shape
        features = [f.view(B, V, *f.shape[1:]) for f in net.feature(images.reshape(B * V, 3, H, W))]
        previous: StageOutput | None = None
        stages: list[StageOutput] = []
        for s, stride in enumerate(net.strides):
            ctx = StageContext(
                index=s,
                stride=stride,
                intrinsics=scale_intrinsics(intrinsics, 1.0 / stride),
                cam_from_world=cam_from_world,
                depth_range=depth_range,
                images=images,
                size=((H + stride - 1) // stride, (W + stride - 1) // stride),
                previous=previous,
                shared=net.shared,
            )
            out = net.forward_stage(s, features[s], ctx)
            stages.append(out)
            previous = out.detached()
        last = stages[-1]
        outputs = [last.depth, upsample_confidence(last.confidence, (H, W))]
        outputs += [t for o in stages[:-1] for t in (o.depth, o.confidence)]
        if net.strides[-1] != 1:
            outputs.append(last.confidence)
        return tuple(outputs)


def small_inverse(A: Tensor) -> Tensor:
    """Inverse of :math:`(..., n, n)` matrices, ``n <= 4``, by cofactors (float64 inside,
    returned in ``A``'s dtype): what ``torch.inverse`` becomes in an exported graph."""
    n = A.shape[-1]
    M = A.to(torch.float64)
    if n == 1:
        inv = 1.0 / M
    elif n == 2:
        a, b, c, d = M[..., 0, 0], M[..., 0, 1], M[..., 1, 0], M[..., 1, 1]
        det = a * d - b * c
        rows = [torch.stack([d, -b], -1), torch.stack([-c, a], -1)]
        inv = torch.stack(rows, -2) / det[..., None, None]
    elif n == 3:
        r0, r1, r2 = M[..., 0, :], M[..., 1, :], M[..., 2, :]
        c0, c1, c2 = (torch.linalg.cross(x, y) for x, y in ((r1, r2), (r2, r0), (r0, r1)))
        det = (r0 * c0).sum(-1)
        inv = torch.stack([c0, c1, c2], -1) / det[..., None, None]
    elif n == 4:
        inv = _inverse_4x4(M)
    else:
        raise ValueError(f"small_inverse handles matrices up to 4x4, got {n}x{n}")
    return inv.to(A.dtype)


def _inverse_4x4(M: Tensor) -> Tensor:
    m = [[M[..., i, j] for j in range(4)] for i in range(4)]
    # 2x2 minors of the top two rows (s) and the bottom two rows (c)
    s = [m[0][a] * m[1][b] - m[1][a] * m[0][b] for a, b in _PAIRS]
    c = [m[2][a] * m[3][b] - m[3][a] * m[2][b] for a, b in _PAIRS]
    det = s[0] * c[5] - s[1] * c[4] + s[2] * c[3] + s[3] * c[2] - s[4] * c[1] + s[5] * c[0]
    # entry (i, j) of the inverse: (-1)^(i + j) times the cofactor expansion of the 3x3
    # minor without column i, along row ROW[j] of M, with the 2x2 minors of the other pair
    # of rows (c for rows 0 and 1, s for rows 2 and 3)
    rows = []
    for i in range(4):
        row = []
        for j, (r, minors) in enumerate(((1, c), (0, c), (3, s), (2, s))):
            t = [m[r][k] * minors[_COMPLEMENT[i][k]] for k in range(4) if k != i]
            cofactor = t[0] - t[1] + t[2]
            row.append(-cofactor if (i + j) % 2 else cofactor)
        rows.append(row)
    return torch.stack([torch.stack(r, -1) for r in rows], -2) / det[..., None, None]


#: Column pairs of the 2x2 minors, in the order the 4x4 cofactor formula uses them.
_PAIRS = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))
#: ``_COMPLEMENT[i][k]``: the index in ``_PAIRS`` of the two columns other than i and k
_COMPLEMENT = [
    [
        _PAIRS.index(tuple(x for x in range(4) if x not in (i, k))) if k != i else -1
        for k in range(4)
    ]
    for i in range(4)
]


class ExportRewrites(torch.overrides.TorchFunctionMode):
    """While active, three operations the ONNX exporter cannot translate compute an
    equivalent it can; the export traces under it:

    - ``torch.inverse`` / ``torch.linalg.inv``: :func:`small_inverse` (ONNX has no
      matrix-inverse operator);
    - zeroing a slice of a complex tensor (``spectrum[..., :k, :] = 0``, GeoMVSNet's
      frequency filter): multiplication by a real 0/1 mask (the exporter has no complex
      ``fill``);
    - ``torch.fft.fftshift`` / ``ifftshift``: the concatenation of the two halves (the
      exporter's complex ``roll`` takes constant shifts only).
    """

    def __torch_function__(
        self, func: Any, types: Any, args: tuple[Any, ...] = (), kwargs: Any = None
    ) -> Any:
        kwargs = kwargs or {}
        if func in (torch.inverse, torch.linalg.inv, Tensor.inverse):
            return small_inverse(args[0])
        if func is Tensor.__setitem__ and _zeroes_complex(args):
            target, index = args[0], args[1]
            mask = torch.ones(target.shape, dtype=target.real.dtype, device=target.device)
            mask[index] = 0
            target.mul_(mask)
            return None
        if func in (torch.fft.fftshift, torch.fft.ifftshift):
            return _shift(args[0], kwargs.get("dim", args[1] if len(args) > 1 else None), func)
        return func(*args, **kwargs)


def _zeroes_complex(args: tuple[Any, ...]) -> bool:
    return (
        len(args) == 3
        and isinstance(args[0], Tensor)
        and args[0].is_complex()
        and isinstance(args[2], int | float)
        and args[2] == 0
    )


def _shift(x: Tensor, dim: Any, func: Any) -> Tensor:
    dims = list(range(x.dim())) if dim is None else [dim] if isinstance(dim, int) else list(dim)
    for d in dims:
        n = x.shape[d]
        k = n - n // 2 if func is torch.fft.fftshift else n // 2
        x = torch.cat([x.narrow(d, k, n - k), x.narrow(d, 0, k)], dim=d)
    return x
