"""The training-speed paths: custom autograd functions and their gradients.

Each fused path is compared, values and gradients, with the plain autograd composition it
replaces, and checked with float64 ``gradcheck``.
"""

from __future__ import annotations

import pytest
import torch
from mvskit_icg.ivf_fpn import gated_sum, intra_view_fusion, row_col_means
from torch import nn

from mvskit.nn.correlation import group_correlation, weighted_view_mean
from mvskit.nn.layers import grouped_mean
from mvskit.utils.threads import split_range
from tests.icg.test_ivf_is_coord_attn import OfficialIVF, _randomise


def _gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def test_gated_sum_gradcheck() -> None:
    gen = _gen(0)
    N, C, H, W = 2, 3, 4, 5
    args = (
        torch.randn(N, C, H, W, generator=gen, dtype=torch.float64),
        torch.randn(N, C, H, W, generator=gen, dtype=torch.float64),
        torch.rand(N, C, H, 1, generator=gen, dtype=torch.float64),
        torch.rand(N, C, 1, W, generator=gen, dtype=torch.float64),
    )
    args = tuple(a.requires_grad_() for a in args)
    assert torch.autograd.gradcheck(gated_sum, args)
    top, x, a_h, a_w = args
    torch.testing.assert_close(gated_sum(top, x, a_h, a_w), top + x * a_w * a_h)


def test_gated_sum_names_mismatched_shapes() -> None:
    x = torch.zeros(1, 2, 3, 4)
    with pytest.raises(ValueError, match=r"a_w \(N, C, 1, W\).*a_w \(1, 2, 4, 1\)"):
        gated_sum(x, x, torch.zeros(1, 2, 3, 1), torch.zeros(1, 2, 4, 1))


def test_accumulate_with_autograd_matches_the_official_block() -> None:
    """Values and every gradient (input, skip, inner conv, block parameters) of
    ``top + IVF(inner(skip))`` in training mode, against the official composition; the
    values bit for bit those of timm's forward."""
    gen = _gen(3)
    ours, official = intra_view_fusion(16, 8), OfficialIVF(16, 8)
    _randomise(official, gen)
    ours.load_state_dict(official.state_dict())
    inner = nn.Conv2d(6, 16, 1, bias=True)
    with torch.no_grad():
        inner.weight.copy_(torch.randn(inner.weight.shape, generator=gen))
        inner.bias.copy_(torch.randn(16, generator=gen))
    skip = torch.randn(2, 6, 5, 9, generator=gen, requires_grad=True)
    top = torch.randn(2, 16, 5, 9, generator=gen, requires_grad=True)
    weight = torch.randn(2, 16, 5, 9, generator=gen)
    ours.train(), official.train()

    def grads(block: nn.Module, fused: bool) -> list[torch.Tensor]:
        for t in (skip, top, *inner.parameters(), *block.parameters()):
            t.grad = None
        out = block.accumulate(top, inner, skip) if fused else top + block(inner(skip))
        (out * weight).sum().backward()
        tensors = (skip, top, *inner.parameters(), *block.parameters())
        return [out.detach()] + [t.grad.clone() for t in tensors]  # type: ignore[union-attr]

    want, got = grads(official, False), grads(ours, True)
    # bit for bit timm's forward (the official block), which the block runs under autograd
    assert torch.equal(got[0], (top + ours(inner(skip))).detach())
    for w, g in zip(want, got, strict=True):
        torch.testing.assert_close(g, w, rtol=1e-4, atol=1e-5)


def test_group_correlation_autograd_matches_the_plain_composition() -> None:
    """Values equal the inference loop; gradients equal those of
    ``grouped_mean(warped * ref)``; float64 gradcheck."""
    gen = _gen(7)
    B, S, C, D, H, W, G = 2, 3, 6, 4, 3, 5, 3
    ref = torch.randn(B, C, H, W, generator=gen, dtype=torch.float64, requires_grad=True)
    warped = torch.randn(B, S, C, D, H, W, generator=gen, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda r, w: group_correlation(r, w, G), (ref, warped))
    out = group_correlation(ref, warped, G)
    with torch.no_grad():
        plain = group_correlation(ref, warped, G)
    assert torch.equal(out.detach(), plain)
    weight = torch.randn(out.shape, generator=gen, dtype=torch.float64)
    grads = torch.autograd.grad((out * weight).sum(), (ref, warped))
    composed = grouped_mean(warped * ref.view(B, 1, C, 1, H, W), 2, G)
    want = torch.autograd.grad((composed * weight).sum(), (ref, warped), retain_graph=True)
    for g, w in zip(grads, want, strict=True):
        torch.testing.assert_close(g, w, rtol=1e-12, atol=1e-12)
    only_warped = torch.autograd.grad((group_correlation(ref.detach(), warped, G)).sum(), warped)
    torch.testing.assert_close(only_warped[0], torch.autograd.grad(composed.sum(), warped)[0])


def _tiny_step(parts: tuple[str, ...]) -> tuple[dict, dict, float]:
    """One forward and backward of a small ICG network in training mode."""
    from mvskit import CascadeMVSNet, load_config
    from mvskit.profiling.forward import bench_batch
    from mvskit.training.run import build_loss

    config = load_config("icg_mvsnet", ["model.feature.base_channels=4"])
    torch.manual_seed(0)
    net = CascadeMVSNet(config).set_gradient_checkpointing(parts).train()
    loss = build_loss(config, net.num_stages)
    batch = bench_batch((64, 64), 3, 2, seed=1)
    batch.depth = 600.0 + 50.0 * torch.rand(2, 64, 64, generator=_gen(2))
    batch.mask = torch.ones(2, 64, 64, dtype=torch.bool)
    total = loss(net(batch), batch).total
    total.backward()
    grads = {k: p.grad.clone() for k, p in net.named_parameters() if p.grad is not None}
    buffers = {k: b.clone() for k, b in net.named_buffers()}
    return grads, buffers, float(total.detach())


def test_view_mean_gives_the_bits_of_a_select_per_source() -> None:
    """The sources are taken by one unbind: values and gradients are those of indexing
    each source, bit for bit."""
    gen = _gen(3)
    B, S, G, D, H, W = 2, 4, 3, 5, 6, 7
    cor = torch.randn(B, S, G, D, H, W, generator=gen, requires_grad=True)
    w = torch.rand(B, S, D, H, W, generator=gen, requires_grad=True)
    grad = torch.randn(B, G, D, H, W, generator=gen)

    def per_source(c: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        weight_sum = 1e-8 + a[:, 0]
        fused = a[:, 0].unsqueeze(1) * c[:, 0]
        for i in range(1, S):
            weight_sum = weight_sum + a[:, i]
            fused = fused + a[:, i].unsqueeze(1) * c[:, i]
        return fused / weight_sum.unsqueeze(1)

    mine, theirs = weighted_view_mean(cor, w), per_source(cor, w)
    assert torch.equal(mine, theirs)
    for a, b in zip(
        torch.autograd.grad(mine, (cor, w), grad), torch.autograd.grad(theirs, (cor, w), grad)
    ):
        assert torch.equal(a, b)
    with torch.no_grad():  # the in-place path
        assert torch.equal(weighted_view_mean(cor, w), theirs)


def test_row_and_column_means_with_one_gradient() -> None:
    gen = _gen(4)
    x = torch.randn(2, 3, 4, 5, generator=gen, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t: row_col_means(t), (x,))
    x32 = x.detach().float().requires_grad_()
    rows, cols = row_col_means(x32)
    assert torch.equal(rows, x32.mean(3, keepdim=True))  # the same operations
    assert torch.equal(cols, x32.mean(2, keepdim=True))
    g_r, g_c = torch.randn_like(rows), torch.randn_like(cols)
    (mine,) = torch.autograd.grad((rows, cols), x32, (g_r, g_c))
    (plain,) = torch.autograd.grad(
        (x32.mean(3, keepdim=True), x32.mean(2, keepdim=True)), x32, (g_r, g_c)
    )
    torch.testing.assert_close(mine, plain, rtol=1e-6, atol=1e-7)
    with torch.no_grad():
        assert not row_col_means(x32)[0].requires_grad


def test_gradient_checkpointing_keeps_gradients_and_batchnorm_buffers() -> None:
    grads, buffers, loss = _tiny_step(())
    for parts in (("features",), ("regularizers",), ("features", "regularizers")):
        g, b, value = _tiny_step(parts)
        assert value == loss, parts
        assert g.keys() == grads.keys(), parts
        for k in grads:
            torch.testing.assert_close(g[k], grads[k], rtol=0, atol=0, msg=f"{parts} {k}")
        for k in buffers:  # running statistics updated once, as without checkpointing
            assert torch.equal(b[k], buffers[k]), f"{parts} {k}"


def test_gradient_checkpointing_names_unknown_parts() -> None:
    from mvskit import CascadeMVSNet, load_config

    net = CascadeMVSNet(load_config("icg_mvsnet", ["model.feature.base_channels=4"]))
    with pytest.raises(ValueError, match="features, regularizers.*'warp'"):
        net.set_gradient_checkpointing(("features", "warp"))


@pytest.mark.parametrize("threads", [1, 2])
def test_compiled_gates_match_torchs_operations(monkeypatch, threads: int) -> None:
    """The compiled loops of the gated sum against torch's operations (the flag off): the
    sum and the map's gradient bit for bit (the same products in the same order), the
    gates' gradients to rounding; on two threads the maps are split between two calls."""
    import mvskit_icg.ivf_fpn as ivf

    gen = _gen(11)
    N, C, H, W = 3, 5, 7, 9  # 15 maps: 7 and 8 on two threads
    base = (
        torch.randn(N, C, H, W, generator=gen).contiguous(memory_format=torch.channels_last),
        torch.randn(N, C, H, W, generator=gen),
        torch.rand(N, C, H, 1, generator=gen),
        torch.rand(N, C, 1, W, generator=gen),
    )
    weight = torch.randn(N, C, H, W, generator=gen)

    parts: list[tuple[int, int]] = []

    def counted(fn, total, threads=None):  # type: ignore[no-untyped-def]
        def part(m0: int, m1: int) -> None:
            parts.append((m0, m1))
            fn(m0, m1)

        split_range(part, total, threads)

    monkeypatch.setattr(ivf, "split_range", counted)

    def run(compiled: bool) -> list[torch.Tensor]:
        monkeypatch.setattr(ivf, "COMPILED_GATES", compiled)
        args = [t.detach().clone().requires_grad_() for t in base]
        out = gated_sum(*args)
        (out * weight).sum().backward()
        return [out.detach()] + [a.grad for a in args]  # type: ignore[misc]

    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        want, got = run(False), run(True)
    finally:
        torch.set_num_threads(previous)
    # the loops ran, forward and backward, each over all 15 maps in `threads` parts
    cover = [(0, 15)] if threads == 1 else [(0, 7), (7, 15)]
    assert sorted(parts) == sorted(cover * 2)
    assert torch.equal(got[0], want[0])
    assert torch.equal(got[1], want[1])  # top's gradient is the incoming one
    assert torch.equal(got[2], want[2])
    torch.testing.assert_close(got[3], want[3], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(got[4], want[4], rtol=1e-5, atol=1e-6)


def test_compiled_gates_leave_half_types_and_double_backward_to_torch() -> None:
    """bfloat16 maps take torch's operations (the loops are for float32 and float64), and
    a backward that is itself differentiated (``create_graph``) too."""
    gen = _gen(12)
    N, C, H, W = 1, 2, 3, 4
    args = [
        torch.randn(N, C, H, W, generator=gen, dtype=torch.float64),
        torch.randn(N, C, H, W, generator=gen, dtype=torch.float64),
        torch.rand(N, C, H, 1, generator=gen, dtype=torch.float64),
        torch.rand(N, C, 1, W, generator=gen, dtype=torch.float64),
    ]
    args = [a.requires_grad_() for a in args]
    assert torch.autograd.gradgradcheck(gated_sum, args)
    half = [a.detach().to(torch.bfloat16).requires_grad_() for a in args]
    out = gated_sum(*half)
    out.sum().backward()
    top, x, a_h, a_w = (a.detach() for a in half)
    assert torch.equal(out.detach(), torch.mul(x, a_w).mul_(a_h).add_(top))
