"""Property tests of view aggregation (group correlation with softmax view weights).

Batches hold two or three samples with their own random features; every result is checked
sample by sample against that sample run alone, in either order.
"""

from __future__ import annotations

import torch
from hypothesis import given
from hypothesis import strategies as st

from mvskit.nn import (
    group_correlation,
    softmax_view_weights,
    streamed_view_mean,
    weighted_view_mean,
)
from mvskit.testing.batches import assert_samples_independent

dims = st.fixed_dictionaries(
    {
        "B": st.integers(2, 3),
        "S": st.integers(1, 4),
        "G": st.sampled_from([1, 2, 4]),
        "per_group": st.integers(1, 3),
        "D": st.integers(2, 5),
        "H": st.integers(1, 4),
        "W": st.integers(1, 4),
        "seed": st.integers(0, 2**16),
        "T": st.floats(0.5, 4.0),
    }
)


def _inputs(d: dict) -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(d["seed"])
    C = d["G"] * d["per_group"]
    ref = torch.randn(d["B"], C, d["H"], d["W"], generator=gen, dtype=torch.float64)
    warped = torch.randn(
        d["B"], d["S"], C, d["D"], d["H"], d["W"], generator=gen, dtype=torch.float64
    )
    return ref, warped


def _aggregate(ref: torch.Tensor, warped: torch.Tensor, G: int, T: float) -> torch.Tensor:
    cor = group_correlation(ref, warped, G)
    return weighted_view_mean(cor, softmax_view_weights(cor, T, ref.shape[1]))


@given(d=dims, data=st.data())
def test_invariant_to_source_order(d: dict, data: st.DataObject) -> None:
    ref, warped = _inputs(d)
    order = data.draw(st.permutations(range(d["S"])))
    base = assert_samples_independent(lambda r, w: _aggregate(r, w, d["G"], d["T"]), [ref, warped])
    torch.testing.assert_close(
        _aggregate(ref, warped[:, list(order)], d["G"], d["T"]),
        base,
        rtol=1e-12,
        atol=1e-12,
    )


@given(d=dims)
def test_identical_sources_give_that_sources_correlation(d: dict) -> None:
    ref, warped = _inputs(d)
    same = warped[:, :1].expand_as(warped).contiguous()
    cor = group_correlation(ref, warped[:, :1], d["G"])
    single = cor[:, 0]
    fused = assert_samples_independent(lambda r, w: _aggregate(r, w, d["G"], d["T"]), [ref, same])
    # exact but for the 1e-8 added to the weight sum: relative error <= 1e-8 / sum of weights
    wsum = d["S"] * softmax_view_weights(cor, d["T"], ref.shape[1])[:, 0]
    bound = (1e-8 / wsum).unsqueeze(1) * single.abs() + 1e-12
    assert ((fused - single).abs() <= bound * 1.01).all()


@given(d=dims)
def test_normalised_view_weights_sum_to_one(d: dict) -> None:
    ref, warped = _inputs(d)
    cor = group_correlation(ref, warped, d["G"])
    w = assert_samples_independent(lambda c: softmax_view_weights(c, d["T"], ref.shape[1]), [cor])
    C = ref.shape[1]
    # each source's weights are a softmax over D scaled by 1/sqrt(C)
    torch.testing.assert_close(w.sum(2), torch.full_like(w.sum(2), C**-0.5))
    # the effective weights a_i / (1e-8 + sum a) sum to one but for the 1e-8: fusing a
    # correlation of ones gives that sum at every element
    total = assert_samples_independent(weighted_view_mean, [torch.ones_like(cor), w])
    slack = (1e-8 / w.sum(1)).unsqueeze(1) * 1.01 + 1e-15
    assert ((total <= 1 + 1e-15) & (total >= 1 - slack)).all()


def _contiguous_group_means(ref: torch.Tensor, warped: torch.Tensor, G: int) -> torch.Tensor:
    """The expected correlation, one explicit sum per group and channel."""
    B, S, C, D, H, W = warped.shape
    k = C // G
    out = torch.zeros(B, S, G, D, H, W, dtype=warped.dtype)
    for g in range(G):
        for c in range(g * k, (g + 1) * k):
            out[:, :, g] += warped[:, :, c] * ref[:, None, c, None]
    return out / k


@given(d=dims, tracked=st.booleans())
def test_group_correlation_is_the_mean_over_contiguous_groups(d: dict, tracked: bool) -> None:
    ref, warped = _inputs(d)
    # with autograd on, group correlation takes another code path than without
    ref, warped = ref.requires_grad_(tracked), warped.requires_grad_(tracked)
    cor = assert_samples_independent(lambda r, w: group_correlation(r, w, d["G"]), [ref, warped])
    assert cor.requires_grad == tracked
    torch.testing.assert_close(
        cor.detach(), _contiguous_group_means(ref.detach(), warped.detach(), d["G"])
    )


@given(d=dims)
def test_aggregation_is_the_same_with_and_without_autograd(d: dict) -> None:
    ref, warped = _inputs(d)
    with torch.no_grad():
        plain = _aggregate(ref, warped, d["G"], d["T"])
    tracked = _aggregate(ref.requires_grad_(True), warped.requires_grad_(True), d["G"], d["T"])
    assert tracked.requires_grad
    torch.testing.assert_close(tracked.detach(), plain, rtol=1e-12, atol=1e-14)


@given(d=dims, dtype=st.sampled_from([torch.float32, torch.float64]))
def test_sources_one_at_a_time_give_the_same_bits(d: dict, dtype: torch.dtype) -> None:
    """The inference path that visits one source at a time (what the network hands an
    aggregator that streams its sources) is the batched aggregation to the bit."""
    ref, warped = (t.to(dtype) for t in _inputs(d))
    with torch.no_grad():
        whole = _aggregate(ref, warped, d["G"], d["T"])
        sources = (warped[:, i : i + 1] for i in range(d["S"]))
        streamed = streamed_view_mean(ref, sources, d["G"], d["T"])
    assert torch.equal(streamed, whole)
