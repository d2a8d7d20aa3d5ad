"""GeoMVSNet's cost regularizer with the previous probability volume as geometry prior.

All kernels are (1, k, k): nothing mixes depth planes. With base width ``b`` (8 in the
official model, whose widths are fixed) and GB = :class:`GeoBlock3d`:

- ``f0`` = conv-BN-ReLU (1,3,3) ``G -> b``;
- ``f1..f5`` = GB to ``2b, 4b, 8b, 16b, 32b`` with strides 2, 1, 2, 1, 2; the prior ``g1``
  (:math:`(B, 1, D, h, w)`) feeds ``f1``, ``g2 = maxpool_{1,2,2}(g1)`` feeds ``f2, f3`` and
  ``g3 = maxpool_{1,2,2}(g2)`` feeds ``f4, f5`` (both concatenations of a block use the
  same map); without a prior the blocks take no geometry channel;
- decoder: ``y = DBR5(f5) + f4; y = DBR3(y) + f3; y = DBR5(y) + f2; y = DBR3(y) + f1;
  y = DBR5(y) + f0`` (transposed conv-BN-ReLU, k5 s2 p2 op1 or k3 s1 p1);
- logits = DBR3 ``b -> 1``: **transposed conv, BN and ReLU**, so logits are >= 0 and
  pixels whose pre-activation values are all <= 0 become exact ties (the first, far
  plane wins them).

Stage maps must be multiples of 8. Without autograd in eval mode the planes run a group at a
time (about :data:`PLANE_GROUP_PIXELS` pixels, at least one plane): the U-Net's maps exist
for one group only.
"""

from __future__ import annotations

from typing import cast

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from mvskit.nn import PlaneConvBnReLU3d, PlaneDeconvBnReLU3d, to_plane_major
from mvskit_baselines.geomvsnet.blocks import GeoBlock3d

_STRIDES = (2, 1, 2, 1, 2)
#: pixels of the plane groups of an inference forward (one 512x640 plane is 327680)
PLANE_GROUP_PIXELS = 1 << 18


class GeoRegNet(nn.Module):
    """:math:`(B, G, D, h, w)` cost and optional :math:`(B, 1, D, h, w)` prior -> logits
    :math:`(B, D, h, w)`."""

    size_multiple = 8

    def __init__(self, in_channels: int, base_channels: int = 8, prior: bool = True) -> None:
        super().__init__()
        geo = 1 if prior else 0
        widths = [base_channels * 2**k for k in range(6)]
        self.conv_init = PlaneConvBnReLU3d(in_channels, widths[0], (1, 3, 3), 1, (0, 1, 1))
        self.encoder = nn.ModuleList(
            GeoBlock3d(widths[k], widths[k + 1], s, geo) for k, s in enumerate(_STRIDES)
        )
        self.decoder = nn.ModuleList(
            PlaneDeconvBnReLU3d(
                widths[k + 1], widths[k], *((5, 2, 2, 1) if s == 2 else (3, 1, 1, 0))
            )
            for k, s in reversed(list(enumerate(_STRIDES)))
        )
        self.prob = PlaneDeconvBnReLU3d(widths[0], 1, 3, 1, 1, 0)
        self.has_prior = prior

    def forward(self, cost: Tensor, prior: Tensor | None = None) -> Tensor:
        if (prior is not None) != self.has_prior:
            raise ValueError(
                "this regularizer was built "
                + ("with" if self.has_prior else "without")
                + " a probability prior"
            )
        B, _, D, H, W = cost.shape
        planes = to_plane_major(cost)
        g1 = to_plane_major(prior) if prior is not None else None
        # no layer mixes planes: without autograd the planes run a group at a time, so
        # the encoder's maps, kept for the decoder, exist for one group only
        step = max(1, PLANE_GROUP_PIXELS // (H * W))
        if torch.is_grad_enabled() or self.training or step >= B * D:
            return self._planes(planes, g1).view(B, D, H, W)
        logits = planes.new_empty(B * D, 1, H, W)
        for i in range(0, B * D, step):
            group = slice(i, i + step)
            logits[group] = self._planes(planes[group], g1[group] if g1 is not None else None)
        return logits.view(B, D, H, W)

    def _planes(self, planes: Tensor, g1: Tensor | None) -> Tensor:
        """Plane-major cost :math:`(N, G, h, w)` and prior :math:`(N, 1, h, w)` -> logits
        :math:`(N, 1, h, w)`."""
        N = planes.shape[0]  # every kernel has depth 1: the plane count is not needed
        g2 = F.max_pool2d(g1, 2, 2) if g1 is not None else None
        g3 = F.max_pool2d(g2, 2, 2) if g2 is not None else None
        feats = [self.conv_init(planes, N)]
        for block, g in zip(self.encoder, (g1, g2, g2, g3, g3)):
            feats.append(block(feats[-1], g, g, N))
        y = feats.pop()
        for deconv in self.decoder:
            # skip + deconv(y); without autograd in place in the skip, in bands of rows
            y = cast(PlaneDeconvBnReLU3d, deconv).add_to(feats.pop(), y)
        return self.prob(y)
