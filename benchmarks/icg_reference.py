"""ICG-MVSNet evaluated in the official implementation's op structure, for side-by-side
benchmarks against mvskit's assembled network with the same weights.

Deliberate reference structure: the official op order, re-implemented for side-by-side
benchmarks. Parts of it (the feature pyramid in :func:`fpn_reference`, the regularizer
in :func:`reg2d_3d`) repeat the structure of ``mvskit/nn/fpn.py`` and
``mvskit/nn/reg2d.py`` on purpose: they must keep the official execution (out-of-place
sums, timm's own attention forward, 3-D convolutions with separate BatchNorm) when
mvskit's modules change theirs, so they are not to be merged with them.

What differs from mvskit's execution (and follows the official code as the reference
specification describes it): the feature pyramid runs once per view; every source is
warped and correlated in its own loop iteration against the reference feature repeated D
times; the regularizer uses ``conv3d`` / ``conv_transpose3d`` with separate BatchNorm3d on
(B, C, D, h, w) volumes. Outputs agree with mvskit's to float rounding (checked by
``bench_icg_forward.py --check``).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from mvskit_icg.ivf_fpn import IntraViewFusion
from torch import Tensor, nn
from torch.profiler import record_function

from mvskit.geometry.camera import projection_matrix, scale_intrinsics
from mvskit.geometry.heads import upsample_confidence, winner_take_all
from mvskit.kernel.records import MVSBatch, MVSOutput, StageOutput
from mvskit.network import CascadeMVSNet, build_network


def homo_warping(src: Tensor, src_proj: Tensor, ref_proj: Tensor, depth: Tensor) -> Tensor:
    """One source, official layout: src (B, C, H, W), projections (B, 4, 4), depth
    (B, D, H, W) -> (B, C, D, H, W)."""
    B, C, H, W = src.shape
    D = depth.shape[1]
    with torch.no_grad():
        proj = torch.matmul(src_proj, torch.inverse(ref_proj))
        rot, trans = proj[:, :3, :3], proj[:, :3, 3:4]
        y, x = torch.meshgrid(
            torch.arange(H, dtype=torch.float32),
            torch.arange(W, dtype=torch.float32),
            indexing="ij",
        )
        xyz = torch.stack((x.reshape(-1), y.reshape(-1), torch.ones(H * W)))
        xyz = xyz.unsqueeze(0).repeat(B, 1, 1)
        rot_xyz = torch.matmul(rot, xyz)
        rot_depth_xyz = rot_xyz.unsqueeze(2).repeat(1, 1, D, 1) * depth.view(B, 1, D, H * W)
        proj_xyz = rot_depth_xyz + trans.view(B, 3, 1, 1)
        z = proj_xyz[:, 2:3]
        z[z == 0] = 1e-9
        proj_xy = proj_xyz[:, :2] / z
        gx = proj_xy[:, 0] / ((W - 1) / 2) - 1
        gy = proj_xy[:, 1] / ((H - 1) / 2) - 1
        grid = torch.stack((gx, gy), dim=3)
    warped = F.grid_sample(
        src, grid.view(B, D * H, W, 2), mode="bilinear", padding_mode="zeros", align_corners=True
    )
    return warped.view(B, C, D, H, W)


def _bn3d(y: Tensor, bn: nn.Module) -> Tensor:
    """BatchNorm3d as the official module runs it: batch statistics (and running-average
    updates) in training mode, running statistics in eval mode."""
    momentum = 0.0 if bn.momentum is None else bn.momentum
    return F.batch_norm(
        y, bn.running_mean, bn.running_var, bn.weight, bn.bias, bn.training, momentum, bn.eps
    )


def _cbr3d(x: Tensor, block: nn.Module) -> Tensor:
    conv = block.conv
    return F.relu(_bn3d(F.conv3d(x, conv.weight, None, conv.stride, conv.padding), block.bn))


def _dbr3d(x: Tensor, block: nn.Module) -> Tensor:
    conv = block.conv
    y = F.conv_transpose3d(x, conv.weight, None, conv.stride, conv.padding, conv.output_padding)
    return F.relu(_bn3d(y, block.bn))


def reg2d_3d(reg: nn.Module, x: Tensor) -> Tensor:
    """reg2d with 3-D convolutions on (B, G, D, h, w)."""
    x0 = _cbr3d(x, reg.conv0)
    x2 = _cbr3d(_cbr3d(x0, reg.conv1), reg.conv2)
    x4 = _cbr3d(_cbr3d(x2, reg.conv3), reg.conv4)
    y = _cbr3d(_cbr3d(x4, reg.conv5), reg.conv6)
    y = x4 + _dbr3d(y, reg.conv7)
    y = x2 + _dbr3d(y, reg.conv9)
    y = x0 + _dbr3d(y, reg.conv11)
    return F.conv3d(y, reg.prob.weight, reg.prob.bias).squeeze(1)


def _coord_attn() -> type[nn.Module]:
    """timm's ``CoordAttn``, imported when the reference structure is built or run (timm
    loads torchvision, about 128 MiB resident, which mvskit's own rows must not carry)."""
    # lazy: timm and torchvision, for the reference rows only
    from timm.layers.coord_attn import CoordAttn

    return CoordAttn


def fpn_reference(fpn: nn.Module, image: Tensor) -> list[Tensor]:
    """The pyramid with out-of-place operations throughout (as the official code)."""
    # reference structure: the official op order, kept apart from mvskit.nn.fpn on purpose
    c0 = fpn.conv0(image)
    c1 = fpn.conv1(c0)
    c2 = fpn.conv2(c1)
    c3 = fpn.conv3(c2)
    outs = [fpn.out1(c3)]
    top = c3
    for inner, lateral, out, skip in zip(
        (fpn.inner1, fpn.inner2, fpn.inner3),
        fpn.lateral,
        (fpn.out2, fpn.out3, fpn.out4),
        (c2, c1, c0),
    ):
        lat = inner(skip)
        # the official block is timm's: its forward, run on the block's own weights
        ivf = isinstance(lateral, IntraViewFusion)
        lat = _coord_attn().forward(lateral, lat) if ivf else lateral(lat)
        top = F.interpolate(top, scale_factor=2.0, mode="bilinear", align_corners=True) + lat
        outs.append(out(top))
    return outs


class ReferenceStructureICG(nn.Module):
    """The weights of an mvskit ICG network, executed in the official op structure."""

    def __init__(self, net: CascadeMVSNet) -> None:
        super().__init__()
        self.net = net

    def forward(self, batch: MVSBatch) -> list[StageOutput]:
        net = self.net
        V = batch.images.shape[1]
        # the scopes of mvskit's forward (mvskit.profiling.step_breakdown reads them)
        with record_function("features"):
            feats = [fpn_reference(net.feature.fpn, batch.images[:, v]) for v in range(V)]
        outputs: list[StageOutput] = []
        previous: StageOutput | None = None
        for s in range(net.num_stages):
            ctx = net.stage_context(s, batch, previous)
            with record_function(f"stage{s}.sample"):
                hyp = net.samplers[s](ctx)
            K = scale_intrinsics(batch.intrinsics, 1.0 / net.strides[s])
            proj = projection_matrix(K, batch.cam_from_world)
            agg = net.aggregators[s]
            with record_function(f"stage{s}.aggregate"):
                fused, volume = self._aggregate(s, agg, feats, proj, hyp, previous)
            with record_function(f"stage{s}.regularize"):
                logits = reg2d_3d(net.regularizers[s].net, volume)
            with record_function(f"stage{s}.head"):
                prob = torch.softmax(logits, 1)
                depth, conf = winner_take_all(prob, hyp)
                upsample_confidence(conf, batch.image_size)
            out = StageOutput(depth=depth, confidence=conf, prob=prob, hypotheses=hyp, cost=fused)
            outputs.append(out)
            previous = out.detached() if self.training else out
        return outputs

    def _aggregate(
        self,
        s: int,
        agg: nn.Module,
        feats: list[list[Tensor]],
        proj: Tensor,
        hyp: Tensor,
        previous: StageOutput | None,
    ) -> tuple[Tensor, Tensor]:
        """Stage ``s``'s per-source warping and group correlation, the softmax-weighted
        fusion and (ICG-MVSNet) Cross-View Aggregation: ``(fused, volume)``."""
        ref = feats[0][s]
        B, C, H, W = ref.shape
        V = len(feats)
        D = hyp.shape[1]
        G = agg.groups
        ref_volume = ref.unsqueeze(2).repeat(1, 1, D, 1, 1)
        weight_sum: Tensor | float = 1e-8
        fused: Tensor | float = 0.0
        for v in range(1, V):
            with record_function(f"stage{s}.warp"):
                warped = homo_warping(feats[v][s], proj[:, v], proj[:, 0], hyp)
            cor = (warped * ref_volume).view(B, G, C // G, D, H, W).mean(2)
            w = torch.softmax(cor.sum(1) / agg.temperature, 1) / math.sqrt(C)
            weight_sum = weight_sum + w
            fused = fused + w.unsqueeze(1) * cor
            del warped, cor
        fused = fused / weight_sum.unsqueeze(1)  # type: ignore[union-attr]
        assert isinstance(fused, Tensor)
        volume = fused
        if getattr(agg, "cross_view", False) and previous is not None:
            coarse = previous.cost
            assert coarse is not None
            c_up = agg.upsample(coarse.reshape(B, -1, *coarse.shape[-2:]))[..., :H, :W]
            c2f = agg.coarse(c_up)
            f2f = (agg.coarse if agg.share_branches else agg.fine)(fused.reshape(B, G * D, H, W))
            stacked = torch.cat((c2f.unsqueeze(1), f2f.unsqueeze(1), fused), dim=1)
            volume = agg.output(stacked.reshape(B, -1, H, W)).view(B, G + 2, D, H, W)
        return fused, volume


def build_reference(config: str = "icg_mvsnet") -> ReferenceStructureICG:
    _coord_attn()  # the official process imports timm up front
    torch.manual_seed(0)
    return ReferenceStructureICG(build_network(config).eval())


def build_mvskit(config: str = "icg_mvsnet") -> CascadeMVSNet:
    torch.manual_seed(0)
    return build_network(config).eval()


class ReferenceTrainStep:
    """One optimiser step of the official ICG-MVSNet training loop on the weights of an
    mvskit network: ``zero_grad``, the forward in the official op structure above (in
    training mode: per-view pyramids with their own BatchNorm statistics, per-source
    warping, 3-D BatchNorm), the loss, ``backward``, ``Adam.step``.

    The loss is the network config's ``loss:`` component, the same cross-entropy over
    stages the official ``MVS4net_loss`` computes (the training-trace parity test pins
    it), applied to the reference structure's stage outputs.
    """

    def __init__(self, config: str = "icg_mvsnet", lr: float = 1e-3) -> None:
        # lazy: the training package is not needed by the forward-only benchmarks
        from mvskit.training.run import build_loss

        torch.manual_seed(0)
        net = build_network(config)
        self.reference = ReferenceStructureICG(net)
        self.loss = build_loss(net.config, net.num_stages)
        self.optimizer = torch.optim.Adam(net.parameters(), lr=lr)

    def __call__(self, batch: MVSBatch) -> float:
        self.reference.train()
        self.optimizer.zero_grad()
        stages = self.reference(batch)
        output = MVSOutput(stages=stages, depth=stages[-1].depth, confidence=stages[-1].confidence)
        with record_function("loss"):
            total = self.loss(output, batch).total
        total.backward()
        self.optimizer.step()
        return float(total.detach())
