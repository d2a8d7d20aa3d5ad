"""``icg.ivf_fpn``: the FPN with Intra-View Fusion on its lateral branches.

Intra-View Fusion is coordinate attention (Hou et al., 2021): for a lateral map ``x`` of
``C`` channels, the row means and column means are concatenated, reduced by a 1x1 conv
with bias to ``m`` channels, batch-normalised and passed through h-swish, split back, and
turned by two 1x1 convs with bias and a sigmoid into per-row and per-column gates;
``out = x * a_w * a_h`` with no residual. It is applied to the three lateral branches of
the pyramid (strides 4, 2, 1), not to the coarsest level. ``timm``'s ``CoordAttn`` with
``rd_channels=m``, ``bias=True`` and ``act_layer=nn.Hardswish`` is exactly this block (the
official network uses it); :class:`IntraViewFusion` has its parameters and forward, bit for
bit, without importing timm (which would load torchvision into every process, about
120 MiB resident).

In the pyramid the block's input is a 1x1 convolution with bias of the skip map
(``x = inner(skip)``), and its output is added to the upsampled top-down map. The pyramid
calls :meth:`IntraViewFusion.accumulate`, which computes ``top + block(inner(skip))``.
Without autograd it works in place and takes the row and column means of ``x`` as
``inner`` of the means of ``skip`` (an affine map commutes with averaging), so the wide
map is never pooled, and forms the gated sum in bands of rows, so ``inner(skip)`` never
exists at full size. With autograd the forward is the official block's, bit for bit, and
the gating and the sum are one function (:func:`gated_sum`) whose backward reduces with
matrix products instead of broadcasting full-size products, and the row and column means
one function (:func:`row_col_means`) whose backward writes one full-size gradient, not two.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Literal, cast

import torch
import torch.nn.functional as F
from pydantic import Field
from torch import Tensor, nn

from mvskit.components import FPN
from mvskit.kernel.config import ComponentConfig
from mvskit.nn.bands import row_bands
from mvskit.utils.threads import split_range

#: whether :func:`gated_sum` runs its compiled loops (``mvskit_icg._gate_kernel``) where
#: they apply (CPU, float32 or float64, under autograd); ``False``: torch's operations,
#: for comparisons
COMPILED_GATES = True


def _compiled(*maps: Tensor) -> bool:
    first = maps[0]
    return (
        COMPILED_GATES
        and first.device.type == "cpu"
        and first.dtype in (torch.float32, torch.float64)
        and all(m.dtype == first.dtype and m.device == first.device for m in maps)
        # not in a graph, and not where the backward itself is differentiated
        and not torch.compiler.is_compiling()
        and not torch.is_grad_enabled()
    )


def _compiled_forward(top: Tensor, x: Tensor, a_h: Tensor, a_w: Tensor) -> Tensor | None:
    """``x * a_w * a_h + top`` by the compiled loop (the same values as torch's three
    operations, in one pass), or ``None`` where it does not apply."""
    if not _compiled(top, x, a_h, a_w):  # gated_sum has checked the shapes
        return None
    from mvskit_icg import _gate_kernel  # lazy: numba, where a training forward runs

    N, C, H, W = x.shape
    out = torch.empty_like(x, memory_format=torch.contiguous_format)
    args = (
        top.contiguous().detach().view(N * C, H, W).numpy(),
        x.detach().view(N * C, H, W).numpy(),
        a_h.detach().view(N * C, H).numpy(),
        a_w.detach().view(N * C, W).numpy(),
        out.detach().view(N * C, H, W).numpy(),
    )
    split_range(lambda m0, m1: _gate_kernel.gated_sum_forward(*args, m0, m1), N * C)
    return out


def _compiled_backward(
    grad: Tensor, x: Tensor, a_h: Tensor, a_w: Tensor
) -> tuple[Tensor, Tensor, Tensor] | None:
    """``(g_x, g_h, g_w)`` of the gated sum by the compiled loop (one pass over ``grad``
    and ``x``), or ``None`` where it does not apply."""
    if not _compiled(grad, x, a_h, a_w):
        return None
    from mvskit_icg import _gate_kernel  # lazy: numba, where a training backward runs

    N, C, H, W = x.shape
    g_x = torch.empty_like(x, memory_format=torch.contiguous_format)
    g_h = a_h.new_empty(N, C, H, 1)
    g_w = a_w.new_empty(N, C, 1, W)
    args = (
        grad.detach().view(N * C, H, W).numpy(),
        x.contiguous().detach().view(N * C, H, W).numpy(),
        a_h.contiguous().detach().view(N * C, H).numpy(),
        a_w.contiguous().detach().view(N * C, W).numpy(),
        g_x.detach().view(N * C, H, W).numpy(),
        g_h.detach().view(N * C, H).numpy(),
        g_w.detach().view(N * C, W).numpy(),
    )
    split_range(lambda m0, m1: _gate_kernel.gated_sum_backward(*args, m0, m1), N * C)
    return g_x, g_h, g_w


class _GatedSum(torch.autograd.Function):
    """``top + x * a_w * a_h`` with one output allocation; the gradients of the gates are
    batched matrix-vector products over the rows and columns of ``g * x``. On CPU float
    maps both directions are compiled loops (``mvskit_icg._gate_kernel``): the forward in
    one pass with torch's values, the backward's three gradients in one pass over ``g``
    and ``x`` (the gates' sums in another order than the products'). Given the 1x1
    convolution that made ``x`` (``skip``, ``weight``, ``bias``), ``x`` is not kept for
    the backward but recomputed there from ``skip`` (kept by that convolution anyway):
    the same values, as the convolution is deterministic, and one full-size map less
    held per pyramid level and view between the forward and the backward."""

    @staticmethod
    def forward(
        ctx: Any,
        top: Tensor,
        x: Tensor,
        a_h: Tensor,
        a_w: Tensor,
        skip: Tensor | None,
        weight: Tensor | None,
        bias: Tensor | None,
    ) -> Tensor:
        out = _compiled_forward(top, x, a_h, a_w)
        if out is None:
            out = torch.mul(x, a_w)
            out.mul_(a_h).add_(top)
        ctx.recompute = skip is not None
        ctx.x_dtype = x.dtype
        if ctx.recompute:
            ctx.save_for_backward(skip, weight, bias, a_h, a_w)
        else:
            ctx.save_for_backward(x, a_h, a_w)
        return out

    @staticmethod
    def backward(ctx: Any, grad: Tensor) -> tuple[Tensor | None, ...]:
        if ctx.recompute:
            skip, weight, bias, a_h, a_w = ctx.saved_tensors
            # at x's type, as an enclosing autocast ran the convolution in the forward
            dt = ctx.x_dtype
            x = F.conv2d(skip.to(dt), weight.to(dt), None if bias is None else bias.to(dt))
            x = x.contiguous()  # as the forward's x, which the views below need
        else:
            x, a_h, a_w = ctx.saved_tensors
        N, C, H, W = x.shape
        need_top, need_x, need_h, need_w = ctx.needs_input_grad[:4]
        grad = grad.contiguous()
        g_h = g_w = g_x = None
        grads = _compiled_backward(grad, x, a_h, a_w) if need_h and need_w else None
        if grads is not None:
            g_x = grads[0] if need_x else None
            return (grad if need_top else None), g_x, grads[1], grads[2], None, None, None
        if need_h or need_w:
            t = (grad * x).view(N * C, H, W)
            del x
            if need_h:
                g_h = torch.bmm(t, a_w.reshape(N * C, W, 1)).view(N, C, H, 1)
            if need_w:
                g_w = torch.bmm(a_h.reshape(N * C, 1, H), t).view(N, C, 1, W)
            del t
        if need_x:
            g_x = torch.mul(grad, a_w).mul_(a_h)
        return (grad if need_top else None), g_x, g_h, g_w, None, None, None


class _RowColMeans(torch.autograd.Function):
    """``(x.mean(3, keepdim=True), x.mean(2, keepdim=True))`` (the same operations, the
    same values) whose backward is one broadcast sum ``g_rows / W + g_cols / H``: two
    means differentiated apart would each write a full-size gradient, and autograd would
    add them."""

    @staticmethod
    def forward(ctx: Any, x: Tensor) -> tuple[Tensor, Tensor]:
        ctx.size = x.shape[-2:]
        return x.mean(3, keepdim=True), x.mean(2, keepdim=True)

    @staticmethod
    def backward(ctx: Any, g_rows: Tensor, g_cols: Tensor) -> Tensor:
        H, W = ctx.size
        return torch.add(g_rows / W, g_cols / H)


def row_col_means(x: Tensor) -> tuple[Tensor, Tensor]:
    """Row means :math:`(N, C, H, 1)` and column means :math:`(N, C, 1, W)` of
    :math:`(N, C, H, W)` maps, differentiable, with one full-size gradient."""
    if torch.is_grad_enabled() and x.requires_grad:
        return cast("tuple[Tensor, Tensor]", _RowColMeans.apply(x))
    return x.mean(3, keepdim=True), x.mean(2, keepdim=True)


def _pointwise(inner: nn.Module) -> bool:
    """Whether ``inner`` is a plain 1x1 convolution, ``F.conv2d(x, weight, bias)``."""
    return (
        isinstance(inner, nn.Conv2d)
        and inner.kernel_size == (1, 1)
        and inner.stride == (1, 1)
        and inner.padding == (0, 0)
        and inner.dilation == (1, 1)
        and inner.groups == 1
    )


def gated_sum(
    top: Tensor,
    x: Tensor,
    a_h: Tensor,
    a_w: Tensor,
    inner: nn.Module | None = None,
    skip: Tensor | None = None,
) -> Tensor:
    """``top + x * a_w * a_h`` for maps :math:`(N, C, H, W)`, row gates :math:`(N, C, H, 1)`
    and column gates :math:`(N, C, 1, W)`, differentiable in all four. Where ``x`` is
    ``inner(skip)`` for a 1x1 :class:`torch.nn.Conv2d` ``inner``, passing both lets the
    backward recompute ``x`` instead of keeping it (same gradients)."""
    shape = tuple(x.shape)
    if (
        tuple(top.shape) != shape
        or a_h.shape != (*shape[:3], 1)
        or a_w.shape
        != (
            *shape[:2],
            1,
            shape[3],
        )
    ):
        raise ValueError(
            f"gated_sum needs top and x of one shape (N, C, H, W) = {shape}, a_h (N, C, H, 1) "
            f"and a_w (N, C, 1, W); got top {tuple(top.shape)}, a_h {tuple(a_h.shape)}, "
            f"a_w {tuple(a_w.shape)}"
        )
    weight = bias = None
    if inner is not None and skip is not None:
        if not _pointwise(inner):
            raise ValueError(
                f"gated_sum recomputes x only for a 1x1 nn.Conv2d (stride 1, no padding, "
                f"dilation or groups), got {inner}"
            )
        weight, bias = inner.weight, inner.bias
    else:
        skip = None
    return cast(
        Tensor,
        _GatedSum.apply(
            top, x.contiguous(), a_h.contiguous(), a_w.contiguous(), skip, weight, bias
        ),
    )


class IntraViewFusion(nn.Module):
    """Coordinate attention as Intra-View Fusion: timm's ``CoordAttn(channels,
    rd_channels=reduced, bias=True, act_layer=nn.Hardswish)``, same submodules and forward.

    Without autograd (inference) the gates are applied to the input in place, which keeps
    one full-size map alive instead of three at the finest pyramid level; with autograd the
    forward is ``x * a_w * a_h``, timm's op for op.
    """

    #: timm's flag, for code that runs ``CoordAttn.forward`` on this block
    has_skip = False

    def __init__(self, channels: int, reduced: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(channels, reduced, kernel_size=1, bias=True)
        self.bn1 = nn.BatchNorm2d(reduced)
        self.act = nn.Hardswish()
        self.conv_h = nn.Conv2d(reduced, channels, kernel_size=1, bias=True)
        self.conv_w = nn.Conv2d(reduced, channels, kernel_size=1, bias=True)
        self.gate = nn.Sigmoid()

    def gates(self, row_means: Tensor, col_means: Tensor) -> tuple[Tensor, Tensor]:
        """``(a_h, a_w)`` from the row means :math:`(N, C, H, 1)` and column means
        :math:`(N, C, 1, W)` of the input."""
        H = row_means.shape[2]
        y = torch.cat([row_means, col_means.transpose(-1, -2)], 2)
        y = self.act(self.bn1(self.conv1(y)))
        y_h, y_w = torch.split(y, [H, y.shape[2] - H], dim=2)
        return self.gate(self.conv_h(y_h)), self.gate(self.conv_w(y_w.transpose(-1, -2)))

    def forward(self, x: Tensor) -> Tensor:
        a_h, a_w = self.gates(*row_col_means(x))
        if torch.is_grad_enabled():
            return x * a_w * a_h
        return x.mul_(a_w).mul_(a_h)

    def accumulate(self, top: Tensor, inner: nn.Module, skip: Tensor) -> Tensor:
        """``top + self(inner(skip))`` for the 1x1 ``inner`` conv of the pyramid.

        Without autograd, ``top`` is updated in place and the pooled means of
        ``inner(skip)`` are ``inner`` of the means of ``skip`` (an affine map commutes with
        averaging), so the wide map is never pooled; the gated sum is formed one band of
        rows at a time (:func:`~mvskit.nn.bands.row_bands`), so ``inner(skip)`` never exists
        at full size. With autograd, the means are those of ``inner(skip)`` (the official
        forward's values) and the sum is :func:`gated_sum`."""
        if torch.is_grad_enabled():
            x = inner(skip)
            a_h, a_w = self.gates(*row_col_means(x))
            # a 1x1 convolution's x is recomputed in the backward, not kept
            return gated_sum(top, x, a_h, a_w, *((inner, skip) if _pointwise(inner) else ()))
        a_h, a_w = self.gates(inner(skip.mean(3, keepdim=True)), inner(skip.mean(2, keepdim=True)))
        if top.is_contiguous(memory_format=torch.channels_last):
            # gates in the maps' channels-last order: the products then run vectorised
            # along the channels (about 3.5x faster, the same values)
            a_h = a_h.contiguous(memory_format=torch.channels_last)
            a_w = a_w.contiguous(memory_format=torch.channels_last)
        for rows in row_bands(skip.shape[-2], skip.shape[-1]):
            # a band of inner(skip) is inner of that band of skip (mvskit.nn.bands)
            x = inner(skip[:, :, rows]).mul_(a_w)
            top[:, :, rows].addcmul_(x, a_h[:, :, rows])
        return top


def intra_view_fusion(channels: int, reduced: int) -> nn.Module:
    """The Intra-View Fusion block on ``channels`` channels with bottleneck ``reduced``."""
    return IntraViewFusion(channels, reduced)


class IntraViewFusionFPN(FPN):
    """FPN whose lateral branches pass through Intra-View Fusion (coordinate attention)."""

    class Config(ComponentConfig):
        type: Literal["icg.ivf_fpn"] = "icg.ivf_fpn"
        base_channels: int = Field(8, ge=1, description="width b of the finest level")
        reduction: int = Field(
            32,
            ge=1,
            description="attention bottleneck is "
            "max(min_reduced_channels, 8b / reduction) channels",
        )
        min_reduced_channels: int = Field(8, ge=1)

    def lateral_factory(self, config: ComponentConfig) -> Callable[[int], nn.Module]:
        assert isinstance(config, IntraViewFusionFPN.Config)

        def make(channels: int) -> nn.Module:
            reduced = max(config.min_reduced_channels, channels // config.reduction)
            return intra_view_fusion(channels, reduced)

        return make
