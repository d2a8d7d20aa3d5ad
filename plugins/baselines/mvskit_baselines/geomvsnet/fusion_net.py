"""GeoMVSNet's geometric-prior-guided feature fusion of the reference view.

Inputs at a stage of size ``n = (h, w)``: the reference image ``rgb`` :math:`(B, 3, h, w)`,
the previous stage's filtered depth upsampled to the stage, ``z`` :math:`(B, 1, h, w)`, the
depth range and the reference feature ``F`` :math:`(B, C, h, w)`. The geometry signal is
``d = (z - near) / (far - near)``, valid where ``d > 0``, pooled three times with
:func:`~mvskit_baselines.geomvsnet.blocks.closest_pool` to ``d2, d3, d4`` (``n/2, n/4, n/8``).
``GB`` is :class:`~mvskit_baselines.geomvsnet.blocks.GeoBlock2d`, ``CBR5`` conv-BN-ReLU
5x5, ``DBR(k, s)`` transposed conv-BN-ReLU (k5 s2: padding 2, output padding 1; k3 s1:
padding 1):

- RGB branch: ``r0 = CBR5(cat(rgb, d))``; ``r1..r5 = GB`` to 16, 32, 64, 128, 256
  channels with strides 2, 1, 2, 1, 2 and geometry (d, d2), (d2, d2), (d2, d3), (d3, d3),
  (d3, d4); decoder ``r4' = DBR5(r5) + r4``, ``r2' = DBR5(r4') + r2``,
  ``r1' = DBR3(r2') + r1``, ``r0' = DBR5(r1') + r0``; ``rgb_depth`` = channel 0 of
  ``DBR3(r0')`` (2 channels).
- Depth branch: ``s0 = CBR5(cat(d, rgb_depth))``; ``s1, s2`` as ``r1, r2``;
  ``s3 = GB(cat(r2', s2))``, ``s4 = GB(s3)``, ``s5 = GB(cat(r4', s4))``.
- Decoder: ``x4 = DBR3(s4 + DBR5(r5 + s5))``; ``x5 = DBR5(x4)`` (32 channels, ``n/2``),
  ``x6 = DBR3(x5)`` (16, ``n/2``), ``x7 = DBR5(x6)`` (8, ``n``): each step takes the previous
  step's output, not the skip sum.
- Tail ``k`` (0, 1, 2 for 32, 16, 8 channels): ``out = DBR3(DBR_k(s_k + x_k) + F)`` with
  ``(s, x) = (s2, x5), (s1, x6), (s0, x7)`` and ``DBR_k`` = DBR5, DBR5, DBR3; it ends in a
  ReLU, so the fused feature is non-negative.

The encoder runs at every stage's own resolution with the same weights; only the tail
depends on the stage, and it is chosen by the feature's channel count. Sizes that are not
multiples of 8 are padded (bottom/right, replicated) and cropped back.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from mvskit.nn import ConvBnReLU2d, DeconvBnReLU2d
from mvskit_baselines.geomvsnet.blocks import GeoBlock2d, closest_pool

_ENCODER = [(16, 2), (32, 1), (64, 2), (128, 1), (256, 2)]


def _add_in_place(a: Tensor, b: Tensor) -> Tensor:
    """``a + b`` into ``a`` (without autograd; the same values as ``a + b``)."""
    return a.add_(b)


def _up5(cin: int, cout: int) -> DeconvBnReLU2d:
    return DeconvBnReLU2d(cin, cout, 5, 2, 2, 1)


def _same3(cin: int, cout: int) -> DeconvBnReLU2d:
    return DeconvBnReLU2d(cin, cout, 3, 1, 1, 0)


def _encoder(in_channels: list[int]) -> nn.ModuleList:
    """Five geometry blocks to 16 ... 256 channels from the given input widths."""
    return nn.ModuleList(GeoBlock2d(i, c, s) for i, (c, s) in zip(in_channels, _ENCODER))


class FusionTail(nn.Module):
    """``out(merge(x) + feature)``."""

    def __init__(self, channels: int, upsample: bool) -> None:
        super().__init__()
        self.merge = _up5(channels, channels) if upsample else _same3(channels, channels)
        self.out = _same3(channels, channels)

    def forward(self, x: Tensor, feature: Tensor) -> Tensor:
        return self.out(self.merge(x) + feature)


class GeometryFusion(nn.Module):
    """The fusion network (fixed widths, about 4.7 M parameters)."""

    #: Output channels of tails 0, 1, 2.
    tail_channels = (32, 16, 8)
    size_multiple = 8

    def __init__(self) -> None:
        super().__init__()
        self.rgb_init = ConvBnReLU2d(4, 8, 5)
        self.rgb_enc = _encoder([8, 16, 32, 64, 128])
        self.rgb_dec4 = _up5(256, 128)
        self.rgb_dec2 = _up5(128, 32)
        self.rgb_dec1 = _same3(32, 16)
        self.rgb_dec0 = _up5(16, 8)
        self.rgb_out = _same3(8, 2)
        self.depth_init = ConvBnReLU2d(2, 8, 5)
        self.depth_enc = _encoder([8, 16, 64, 64, 256])  # layers 3 and 5 also take r2', r4'
        self.dec3 = _up5(256, 128)
        self.dec4 = _same3(128, 64)
        self.dec5 = _up5(64, 32)
        self.dec6 = _same3(32, 16)
        self.dec7 = _up5(16, 8)
        self.tails = nn.ModuleList(
            [FusionTail(32, True), FusionTail(16, True), FusionTail(8, False)]
        )

    def forward(
        self, rgb: Tensor, depth: Tensor, depth_range: Tensor, feature: Tensor, tail: int
    ) -> Tensor:
        """Fused reference feature :math:`(B, C, h, w)`.

        Args:
            rgb: :math:`(B, 3, h, w)`; depth: :math:`(B, 1, h, w)` previous filtered depth;
            depth_range: :math:`(B, 2)`; feature: :math:`(B, C, h, w)` with
            ``C = tail_channels[tail]``.
        """
        if tail not in range(len(self.tails)):
            raise ValueError(f"fusion tail {tail} does not exist (0, 1 or 2)")
        H, W = feature.shape[-2:]
        ph, pw = (-H) % self.size_multiple, (-W) % self.size_multiple
        if ph or pw:
            rgb, depth, feature = (
                F.pad(t, (0, pw, 0, ph), mode="replicate") for t in (rgb, depth, feature)
            )
        near = depth_range[:, 0].view(-1, 1, 1, 1)
        far = depth_range[:, -1].view(-1, 1, 1, 1)
        d = (depth - near) / (far - near)
        valid = torch.where(d > 0, torch.ones_like(d), torch.zeros_like(d))
        d2, m2 = closest_pool(d, valid)
        d3, m3 = closest_pool(d2, m2)
        d4, _ = closest_pool(d3, m3)
        geo = [(d, d2), (d2, d2), (d2, d3), (d3, d3), (d3, d4)]

        # each map is dropped once its last use is done (and without autograd the skip
        # sums are formed in place): at full resolution the maps of both branches would
        # otherwise all be alive at the end
        add = _add_in_place if not torch.is_grad_enabled() else torch.add
        r0 = self.rgb_init(torch.cat((rgb, d), dim=1))
        r = [r0]
        for block, (g1, g2) in zip(self.rgb_enc, geo):
            r.append(block(r[-1], g1, g2))
        r5 = r[5]
        r4p = add(self.rgb_dec4(r5), r[4])
        r2p = add(self.rgb_dec2(r4p), r[2])
        r1p = add(self.rgb_dec1(r2p), r[1])
        del r
        r0p = add(self.rgb_dec0(r1p), r0)
        del r0, r1p
        rgb_depth = self.rgb_out(r0p)[:, :1]
        del r0p

        s0 = self.depth_init(torch.cat((d, rgb_depth), dim=1))
        del rgb_depth
        enc = self.depth_enc
        s1 = enc[0](s0, *geo[0])
        s2 = enc[1](s1, *geo[1])
        s3 = enc[2](torch.cat((r2p, s2), dim=1), *geo[2])
        del r2p
        s4 = enc[3](s3, *geo[3])
        del s3
        s5 = enc[4](torch.cat((r4p, s4), dim=1), *geo[4])
        del r4p, geo, d2, d3, d4
        skip = (s2, s1, s0)[tail]  # the other tails' skips are not needed
        del s0, s1, s2

        x = self.dec5(self.dec4(add(s4, self.dec3(add(r5, s5)))))
        del r5, s4, s5
        for step in (self.dec6, self.dec7)[:tail]:
            x = step(x)
        return self.tails[tail](add(skip, x), feature)[..., :H, :W]
