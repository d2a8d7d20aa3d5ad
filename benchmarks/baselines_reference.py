"""MVSTER and GeoMVSNet evaluated in the official implementations' op structure, for
side-by-side benchmarks against mvskit's assembled networks with the same weights.

What differs from mvskit's execution (and follows the official code as the reference
specifications describe it):

- every feature pyramid runs once per view in the default memory order, completely: for
  GeoMVSNet both pyramids compute all four levels, as the official code does (it only reads
  the coarse pyramid's stride-8 level and the fine pyramid's three finer ones);
- every source is warped on its own (one ``grid_sample`` of a (B, C, D h, w) grid) and
  correlated against the reference feature repeated D times, in a loop over sources;
- the regularizers use ``conv3d`` / ``conv_transpose3d`` with separate BatchNorm3d (the
  stored running statistics, not folded into the convolutions) on (B, C, D, h, w) volumes,
  joined with ``torch.cat``;
- GeoMVSNet's geometry fusion network is plain 2-D convolution / transposed convolution,
  BatchNorm and ReLU with ``torch.cat`` joins, evaluated out of place; its probability prior
  is upsampled with ``scale_factor=2`` and pooled along D with ``max_pool3d``.

Depth hypotheses, the relative projections, the sparse depth pooling and the frequency filter
are the same arithmetic in both, so mvskit's own functions are used for them. Outputs agree
with mvskit's to float rounding (checked by ``bench_baselines_forward.py --check``).
"""

from __future__ import annotations

import math
from typing import Any

import torch
import torch.nn.functional as F
from mvskit_baselines.geomvsnet.blocks import closest_pool
from mvskit_baselines.geomvsnet.filter import frequency_filter
from mvskit_baselines.geomvsnet.fusion_net import GeometryFusion
from mvskit_baselines.geomvsnet.regnet import GeoRegNet
from torch import Tensor, nn

from benchmarks.icg_reference import (
    ReferenceStructureICG,
    _cbr3d,
    _dbr3d,
    fpn_reference,
    homo_warping,
)
from mvskit.geometry.camera import projection_matrix, scale_intrinsics
from mvskit.geometry.heads import winner_take_all
from mvskit.kernel.records import MVSBatch, StageOutput
from mvskit.network import CascadeMVSNet, build_network

CONFIGS = ("mvster", "geomvsnet")


class ReferenceStructureMVSTER(ReferenceStructureICG):
    """The weights of an mvskit MVSTER network, executed in the official op structure.

    ICG-MVSNet's official code grew out of MVSTER's (same stage network, warping, epipolar
    aggregation, reg2d and hypotheses); without ICG's lateral attention and cross-view
    aggregation, :class:`~benchmarks.icg_reference.ReferenceStructureICG` runs exactly
    MVSTER's operations: the plain pyramid once per view, a loop over sources with the
    repeated reference volume, softmax view weights, reg2d in 3-D convolutions and a
    full-resolution confidence at every stage.
    """

    def __init__(self, net: CascadeMVSNet) -> None:
        fpn = getattr(net.feature, "fpn", None)
        if fpn is None or not all(isinstance(m, nn.Identity) for m in fpn.lateral):
            raise ValueError("the MVSTER reference structure needs the plain mvskit.fpn pyramid")
        if any(getattr(agg, "cross_view", False) for agg in net.aggregators):
            raise ValueError("the MVSTER reference structure has no cross-view aggregation")
        super().__init__(net)


def epipolar_cost(
    ref: Tensor,
    sources: list[Tensor],
    projections: Tensor,
    hypotheses: Tensor,
    groups: int,
    temperature: float,
) -> Tensor:
    """The official stage network's aggregation: for each source in order, warp it, take
    the group-wise mean correlation with the repeated reference volume, weight it per plane
    with ``softmax_D(sum_g / T) / sqrt(C)`` and accumulate; ``projections`` (B, V, 4, 4)."""
    B, C, H, W = ref.shape
    D = hypotheses.shape[1]
    ref_volume = ref.unsqueeze(2).repeat(1, 1, D, 1, 1)
    total_weight: Tensor | float = 1e-8
    total: Tensor | float = 0.0
    for v, src in enumerate(sources, start=1):
        warped = homo_warping(src, projections[:, v], projections[:, 0], hypotheses)
        similarity = (warped * ref_volume).view(B, groups, C // groups, D, H, W).mean(2)
        view_weight = torch.softmax(similarity.sum(1) / temperature, 1) / math.sqrt(C)
        total_weight = total_weight + view_weight
        total = total + view_weight.unsqueeze(1) * similarity
        del warped, similarity
    return total / total_weight.unsqueeze(1)  # type: ignore[union-attr]


def _cbr2d(x: Tensor, block: Any) -> Tensor:
    """conv (or transposed conv) -> BatchNorm2d with running statistics -> ReLU."""
    return F.relu(block.bn(block.conv(x)))


def _conv_bn(x: Tensor, conv: Any, bn: Any) -> Tensor:
    """A 2-D or 3-D convolution without bias, then batch norm with running statistics."""
    op = F.conv3d if conv.weight.dim() == 5 else F.conv2d
    y = op(x, conv.weight, None, conv.stride, conv.padding)
    return F.batch_norm(y, bn.running_mean, bn.running_var, bn.weight, bn.bias, False, 0.0, bn.eps)


def geo_block(x: Tensor, g1: Tensor | None, g2: Tensor | None, block: Any) -> Tensor:
    """GeoMVSNet's geometry residual block (2-D in the fusion network, 3-D in the
    regularizer): ``cat(x, g1)`` before the first conv, ``cat(g2, y)`` before the second,
    a projected shortcut of the first concatenation."""
    if g1 is not None:
        x = torch.cat((x, g1), dim=1)
    y = F.relu(_conv_bn(x, block.conv1, block.bn1))
    if g2 is not None:
        y = torch.cat((g2, y), dim=1)
    y = _conv_bn(y, block.conv2, block.bn2)
    return F.relu(y + _conv_bn(x, block.shortcut_conv, block.shortcut_bn))


def fusion_reference(
    net: GeometryFusion, rgb: Tensor, depth: Tensor, depth_range: Tensor, feature: Tensor, tail: int
) -> Tensor:
    """GeoMVSNet's geometric-prior-guided feature fusion, official layer by layer."""
    near = depth_range[:, 0].view(-1, 1, 1, 1)
    far = depth_range[:, -1].view(-1, 1, 1, 1)
    d = (depth - near) / (far - near)
    valid = (d > 0).float()
    d2, m2 = closest_pool(d, valid)
    d3, m3 = closest_pool(d2, m2)
    d4, _ = closest_pool(d3, m3)

    r0 = _cbr2d(torch.cat((rgb, d), dim=1), net.rgb_init)
    r1 = geo_block(r0, d, d2, net.rgb_enc[0])
    r2 = geo_block(r1, d2, d2, net.rgb_enc[1])
    r3 = geo_block(r2, d2, d3, net.rgb_enc[2])
    r4 = geo_block(r3, d3, d3, net.rgb_enc[3])
    r5 = geo_block(r4, d3, d4, net.rgb_enc[4])
    r4_up = _cbr2d(r5, net.rgb_dec4) + r4
    r2_up = _cbr2d(r4_up, net.rgb_dec2) + r2
    r1_up = _cbr2d(r2_up, net.rgb_dec1) + r1
    r0_up = _cbr2d(r1_up, net.rgb_dec0) + r0
    rgb_depth = _cbr2d(r0_up, net.rgb_out)[:, :1]

    s0 = _cbr2d(torch.cat((d, rgb_depth), dim=1), net.depth_init)
    s1 = geo_block(s0, d, d2, net.depth_enc[0])
    s2 = geo_block(s1, d2, d2, net.depth_enc[1])
    s3 = geo_block(torch.cat((r2_up, s2), dim=1), d2, d3, net.depth_enc[2])
    s4 = geo_block(s3, d3, d3, net.depth_enc[3])
    s5 = geo_block(torch.cat((r4_up, s4), dim=1), d3, d4, net.depth_enc[4])

    x3 = _cbr2d(r5 + s5, net.dec3)
    x4 = _cbr2d(s4 + x3, net.dec4)
    x5 = _cbr2d(x4, net.dec5)
    if tail == 0:
        merged = s2 + x5
    else:
        x6 = _cbr2d(x5, net.dec6)
        merged = s1 + x6 if tail == 1 else s0 + _cbr2d(x6, net.dec7)
    head = net.tails[tail]
    return _cbr2d(_cbr2d(merged, head.merge) + feature, head.out)


def georeg_reference(reg: GeoRegNet, cost: Tensor, prior: Tensor | None) -> Tensor:
    """GeoMVSNet's regularizer on (B, G, D, h, w) with 3-D convolutions -> (B, D, h, w)."""
    g1 = prior
    g2 = F.max_pool3d(g1, (1, 2, 2)) if g1 is not None else None
    g3 = F.max_pool3d(g2, (1, 2, 2)) if g2 is not None else None
    f0 = _cbr3d(cost, reg.conv_init)
    f1 = geo_block(f0, g1, g1, reg.encoder[0])
    f2 = geo_block(f1, g2, g2, reg.encoder[1])
    f3 = geo_block(f2, g2, g2, reg.encoder[2])
    f4 = geo_block(f3, g3, g3, reg.encoder[3])
    f5 = geo_block(f4, g3, g3, reg.encoder[4])
    y = _dbr3d(f5, reg.decoder[0]) + f4
    y = _dbr3d(y, reg.decoder[1]) + f3
    y = _dbr3d(y, reg.decoder[2]) + f2
    y = _dbr3d(y, reg.decoder[3]) + f1
    y = _dbr3d(y, reg.decoder[4]) + f0
    return _dbr3d(y, reg.prob).squeeze(1)


class ReferenceStructureGeoMVSNet(nn.Module):
    """The weights of an mvskit GeoMVSNet network, executed in the official op structure."""

    def __init__(self, net: CascadeMVSNet) -> None:
        super().__init__()
        if not hasattr(net.feature, "coarse") or "geo_fusion" not in net.shared:
            raise ValueError("the GeoMVSNet reference structure needs a geomvsnet network")
        self.net = net

    def forward(self, batch: MVSBatch) -> list[StageOutput]:
        net = self.net
        H, W = batch.image_size
        if H % 64 or W % 64:
            raise ValueError(f"GeoMVSNet takes sizes that are multiples of 64, not {H}x{W}")
        V = batch.images.shape[1]
        feature: Any = net.feature
        fine = [fpn_reference(feature.fine, batch.images[:, v]) for v in range(V)]
        coarse = [fpn_reference(feature.coarse, batch.images[:, v]) for v in range(V)]
        feats = [[coarse[v][0], *fine[v][1:]] for v in range(V)]
        fusion: Any = net.shared["geo_fusion"]
        outputs: list[StageOutput] = []
        previous: StageOutput | None = None
        for s in range(net.num_stages):
            ctx = net.stage_context(s, batch, previous)
            hyp = net.samplers[s](ctx)
            stride = net.strides[s]
            proj = projection_matrix(
                scale_intrinsics(batch.intrinsics, 1.0 / stride), batch.cam_from_world
            )
            agg: Any = net.aggregators[s]
            reg: Any = net.regularizers[s]
            ref = feats[0][s]
            if agg.fuses:
                assert previous is not None
                rgb = F.interpolate(
                    batch.images[:, 0],
                    scale_factor=1.0 / stride,
                    mode="bilinear",
                    align_corners=False,
                )
                depth = F.interpolate(
                    previous.extras["depth_filtered"].unsqueeze(1),
                    scale_factor=2.0,
                    mode="bilinear",
                    align_corners=False,
                )
                ref = fusion_reference(fusion, rgb, depth, batch.depth_range, ref, agg.tail)
            sources = [feats[v][s] for v in range(1, V)]
            cost = epipolar_cost(ref, sources, proj, hyp, agg.groups, agg.temperature)
            prior = None
            if reg.uses_prior:
                assert previous is not None
                up = F.interpolate(
                    previous.prob, scale_factor=2.0, mode="bilinear", align_corners=False
                )
                prior = up.unsqueeze(1)
                factor = prior.shape[2] // hyp.shape[1]
                if factor > 1:
                    prior = F.max_pool3d(prior, (factor, 1, 1))
            logits = georeg_reference(reg.net, cost, prior)
            prob = torch.softmax(logits, 1)
            depth_s, conf = winner_take_all(prob, hyp)
            out = StageOutput(depth=depth_s, confidence=conf, prob=prob, hypotheses=hyp)
            if agg.rho is not None:
                out.extras["depth_filtered"] = frequency_filter(depth_s, agg.rho)
            outputs.append(out)
            previous = out
        return outputs


Reference = ReferenceStructureMVSTER | ReferenceStructureGeoMVSNet

REFERENCES: dict[str, type[Reference]] = {
    "mvster": ReferenceStructureMVSTER,
    "geomvsnet": ReferenceStructureGeoMVSNet,
}


def calibrate(net: CascadeMVSNet, batch: MVSBatch, seed: int = 0) -> CascadeMVSNet:
    """Draws every BatchNorm's affine parameters (scale in [0.5, 1.5], shift in [0, 0.5])
    and sets its running statistics to those of one training-mode forward of ``batch``.

    A freshly initialised network has identity batch norms and activations that shrink
    layer by layer, so its probability volumes are nearly flat and their arg-max is decided
    by rounding; calibrated, every layer works at unit scale, the stages choose clearly
    different depths at different pixels, and a batch norm applied wrongly changes them.
    """
    gen = torch.Generator().manual_seed(seed)
    norms = [m for m in net.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    momenta = [bn.momentum for bn in norms]
    with torch.no_grad():
        for bn in norms:
            bn.weight.uniform_(0.5, 1.5, generator=gen)
            bn.bias.uniform_(0.0, 0.5, generator=gen)
            bn.reset_running_stats()
            bn.momentum = None  # a cumulative average: this forward's statistics
        net.train()
        net(batch)
    net.eval()
    for bn, momentum in zip(norms, momenta):
        bn.momentum = momentum
    return net


def build_reference(config: str = "mvster") -> Reference:
    torch.manual_seed(0)
    return REFERENCES[config](build_network(config).eval())


def build_mvskit(config: str = "mvster") -> CascadeMVSNet:
    torch.manual_seed(0)
    return build_network(config).eval()
