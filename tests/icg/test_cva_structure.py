"""Structure of ``icg.cva``: which output channels read which input, and known answers.

With the 1x1 output conv set to the identity, the coarse channels must depend on the
previous stage's volume only, and the fine channels and the G groups on this stage's only.
With the branches set to select one (group, plane) channel each, the volume has a known
answer computed here with numpy from the inputs, which pins the ``g D + d`` flattening of
both volumes, the x2 upsampling and the ``n D_f + d`` split of each branch.
"""

from __future__ import annotations

import copy
import re
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
import torch
from torch import Tensor, nn

from mvskit.testing.conformance import capture, mixed_batch
from tests.icg.helpers import tiny_cva

N_C, N_F = 2, 3
TEMPERATURE = 2.0


@pytest.fixture(scope="module")
def stages() -> list[tuple[Any, ...]]:
    """``(aggregator, ref, warped, ctx)`` of stages 2 and 3 (stage 3: D_c = 4, D_f = 3)."""
    net = tiny_cva(N_C, N_F, temperature=TEMPERATURE)
    seen = capture(net, "aggregator", mixed_batch(dtype=torch.float64))
    return [(net.aggregators[s], *args, ctx) for s, (args, ctx) in enumerate(seen) if s in (1, 2)]


def _set_identity_output(agg: Any, shift: int = 0) -> None:
    """Output conv: out channel ``k`` = in channel ``(k + shift) mod K`` (identity for 0)."""
    K = agg.output.weight.shape[0]
    weight = torch.zeros_like(agg.output.weight)
    for k in range(K):
        weight[k, (k + shift) % K, 0, 0] = 1.0
    with torch.no_grad():
        agg.output.weight.copy_(weight)
        agg.output.bias.zero_()


def _with_previous_cost(ctx: Any, cost: Tensor) -> Any:
    return replace(ctx, previous=replace(ctx.previous, cost=cost))


def _random_like(x: Tensor, seed: int, low: float = -1.0) -> Tensor:
    gen = torch.Generator().manual_seed(seed)
    return low + (1 - low) * torch.rand(x.shape, generator=gen, dtype=x.dtype)


def test_coarse_channels_read_only_the_previous_volume_and_fine_ones_only_this_one(
    stages,
) -> None:
    for agg, ref, warped, ctx in stages:
        agg = copy.deepcopy(agg)
        _set_identity_output(agg)
        with torch.no_grad():
            base = agg(ref, warped, ctx).volume
            other_prev = agg(
                ref, warped, _with_previous_cost(ctx, _random_like(ctx.previous.cost, 1))
            ).volume
            other_now = agg(_random_like(ref, 2), _random_like(warped, 3), ctx).volume
        coarse, rest = slice(0, N_C), slice(N_C, None)
        # a new previous volume changes the coarse channels only
        torch.testing.assert_close(other_prev[:, rest], base[:, rest], rtol=0, atol=0)
        assert (other_prev[:, coarse] - base[:, coarse]).abs().amax(dim=(0, 2, 3, 4)).min() > 0
        # new inputs of this stage change the fine channels and the groups only
        torch.testing.assert_close(other_now[:, coarse], base[:, coarse], rtol=0, atol=0)
        assert (other_now[:, rest] - base[:, rest]).abs().amax(dim=(0, 2, 3, 4)).min() > 0


def test_zero_inputs_leave_a_constant_branch_and_zero_groups(stages) -> None:
    """Previous volume only (this stage's features zero): the groups are zero and the fine
    channels the same at every pixel; this stage only (previous volume zero): the coarse
    channels the same at every pixel."""
    for agg, ref, warped, ctx in stages:
        agg = copy.deepcopy(agg)
        _set_identity_output(agg)
        with torch.no_grad():
            prev_only = agg(torch.zeros_like(ref), warped, ctx).volume
            now_only = agg(
                ref, warped, _with_previous_cost(ctx, torch.zeros_like(ctx.previous.cost))
            )
        now_only = now_only.volume
        fine, groups = slice(N_C, N_C + N_F), slice(N_C + N_F, None)
        assert (prev_only[:, groups] == 0).all()
        for vol, part in ((prev_only, fine), (now_only, slice(0, N_C))):
            flat = vol[:, part]
            torch.testing.assert_close(flat, flat[..., :1, :1].expand_as(flat), rtol=0, atol=1e-12)
        assert (now_only[:, groups] != 0).any() and (prev_only[:, 0:N_C] != 0).any()


def _fused_numpy(ref: np.ndarray, warped: np.ndarray, groups: int) -> np.ndarray:
    """Group correlation with softmax view weights, :math:`(B, G, D, h, w)`."""
    B, S, C, D, h, w = warped.shape
    k = C // groups
    cor = np.zeros((B, S, groups, D, h, w))
    for g in range(groups):
        cor[:, :, g] = (
            warped[:, :, g * k : (g + 1) * k] * ref[:, None, g * k : (g + 1) * k, None]
        ).mean(2)
    logits = cor.sum(2) / TEMPERATURE
    a = np.exp(logits - logits.max(2, keepdims=True))
    a = a / a.sum(2, keepdims=True) / np.sqrt(C)
    return (a[:, :, None] * cor).sum(1) / (1e-8 + a.sum(1))[:, None]


def _identity_batchnorm(block: Any) -> None:
    bn = block.bn
    with torch.no_grad():
        bn.running_mean.zero_()
        bn.running_var.fill_(1.0)
        bn.weight.fill_(1.0)
        bn.bias.zero_()
    bn.eps = 0.0


def _select(conv: nn.Conv2d, pairs: list[tuple[int, int]]) -> None:
    """Output channel ``o`` = input channel ``i`` at the kernel centre, for ``(o, i)``."""
    weight = torch.zeros_like(conv.weight)
    c = conv.weight.shape[-1] // 2
    for o, i in pairs:
        weight[o, i, c, c] = 1.0
    with torch.no_grad():
        conv.weight.copy_(weight)


def test_known_answer_of_the_flattening_upsampling_and_stacking(stages) -> None:
    for agg, ref, warped, ctx in stages:
        agg = copy.deepcopy(agg)
        B, _, h, w = ref.shape
        G, Df = agg.groups, warped.shape[3]
        prev = ctx.previous.cost
        Gc, Dc = prev.shape[1:3]
        # positive inputs, so that every ReLU passes its input
        ref_p, warped_p = _random_like(ref, 4, 0.1), _random_like(warped, 5, 0.1)
        prev_p = _random_like(prev, 6, 0.1)
        # the upsampling as nearest x2: transposed k4 s2 p1 taps 1 and 2 only
        up = agg.upsample.conv
        weight = torch.zeros_like(up.weight)
        for c in range(weight.shape[0]):
            weight[c, c, 1:3, 1:3] = 1.0
        with torch.no_grad():
            up.weight.copy_(weight)
        # coarse channel n, plane d reads previous group n + 1, plane (d + 1) mod D_c;
        # fine channel n, plane d reads this stage's group (2 n + 1) mod G, plane d
        g_c = [(n + 1) % Gc for n in range(N_C)]
        g_f = [(2 * n + 1) % G for n in range(N_F)]
        plane = [(d + 1) % Dc for d in range(Df)]
        _select(
            agg.coarse[0].conv,
            [(n * Dc + e, g_c[n] * Dc + e) for n in range(N_C) for e in range(Dc)],
        )
        _select(
            agg.coarse[1].conv,
            [(n * Df + d, n * Dc + plane[d]) for n in range(N_C) for d in range(Df)],
        )
        _select(
            agg.fine[0].conv, [(n * Df + d, g_f[n] * Df + d) for n in range(N_F) for d in range(Df)]
        )
        _select(agg.fine[1].conv, [(k, k) for k in range(N_F * Df)])
        for block in (agg.upsample, *agg.coarse, *agg.fine):
            _identity_batchnorm(block)
        # the output conv moves every (channel, plane) one step along the flattened axis
        _set_identity_output(agg, shift=1)
        with torch.no_grad():
            out = agg(ref_p, warped_p, _with_previous_cost(ctx, prev_p))
        fused = _fused_numpy(ref_p.numpy(), warped_p.numpy(), G)
        P = prev_p.numpy()
        coarse = np.stack(
            [
                np.stack(
                    [
                        P[:, g_c[n], plane[d]].repeat(2, 1).repeat(2, 2)[:, :h, :w]
                        for d in range(Df)
                    ],
                    1,
                )
                for n in range(N_C)
            ],
            1,
        )
        fine = fused[:, g_f]
        stack = np.concatenate([coarse, fine, fused], 1)  # (B, N_c + N_f + G, Df, h, w)
        flat = stack.reshape(B, -1, h, w)  # channel k = c D_f + d
        want = np.roll(flat, -1, axis=1).reshape(stack.shape)
        np.testing.assert_allclose(out.volume.numpy(), want, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(out.shared.numpy(), fused, rtol=1e-9, atol=1e-12)


def _spec(prev_stride: int, stride: int, prev_cost: tuple[int, int], groups_d: int):
    from mvskit.kernel.records import AggregatorSpec, CostSpec, RegularizerSpec

    first = RegularizerSpec(
        index=0,
        num_stages=2,
        stride=prev_stride,
        feature_channels=32,
        num_hypotheses=prev_cost[1],
        cost_channels=prev_cost[0],
    )
    return AggregatorSpec(
        index=1,
        num_stages=2,
        stride=stride,
        feature_channels=32,
        num_hypotheses=groups_d,
        previous=first,
        previous_cost=CostSpec(*prev_cost),
    )


def test_a_previous_stage_at_another_stride_ratio_is_refused() -> None:
    from mvskit_icg.cva import CrossViewAggregation

    config = CrossViewAggregation.Config(groups=8, coarse_channels=1, fine_channels=1)
    message = (
        "cross-view aggregation upsamples the previous cost volume x2, but the previous "
        "stage has stride 8 and this one 2"
    )
    with pytest.raises(ValueError, match="^" + re.escape(message) + "$"):
        CrossViewAggregation(config, _spec(8, 2, (8, 4), 4))
    assert CrossViewAggregation(config, _spec(4, 2, (8, 4), 4)).out_channels == 10


def test_shared_branches_need_equal_volumes() -> None:
    from mvskit_icg.cva import CrossViewAggregation

    config = CrossViewAggregation.Config(
        groups=8, coarse_channels=1, fine_channels=1, share_branches=True
    )
    message = "share_branches needs equal coarse and fine volumes, got G*D 64 vs 32 and D 8 vs 4"
    with pytest.raises(ValueError, match="^" + re.escape(message) + "$"):
        CrossViewAggregation(config, _spec(8, 4, (8, 8), 4))
    shared = CrossViewAggregation(config, _spec(8, 4, (8, 4), 4))
    assert not hasattr(shared, "fine") and shared.out_channels == 10
