"""The baseline losses against independent computations, and one training step of each
baseline preset."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from mvskit_baselines.geomvsnet.loss import (
    GeoMVSNetLoss,
    depth_distribution_similarity,
    pixel_wise_loss,
)
from mvskit_baselines.mvster.loss import ot_stage_loss

import mvskit
from mvskit.kernel.config import load_config
from mvskit.kernel.records import MVSOutput, StageOutput
from mvskit.training.run import build_loss
from tests.baselines.synthetic import plane_batch


def _sinkhorn_numpy(nu: np.ndarray, mu: np.ndarray, iterations: int, eps: float) -> float:
    """Multiplicative-domain Sinkhorn with the kernel exp(+M / eps), from a = 1."""
    D = len(nu)
    M = np.abs(np.subtract.outer(np.arange(D), np.arange(D))).astype(np.float64)
    K = np.exp(M / eps)
    a = np.ones(D)
    b = np.ones(D)
    for _ in range(iterations):
        b = (mu + 1e-12) / (K.T @ a)
        a = (nu + 1e-12) / (K @ b)
    return float((a[:, None] * K * b[None, :] * M).sum())


def _stage(B=2, D=5, H=3, W=4, seed=0):
    gen = torch.Generator().manual_seed(seed)
    prob = torch.softmax(torch.randn(B, D, H, W, generator=gen, dtype=torch.float64), dim=1)
    hyp = torch.linspace(900, 500, D, dtype=torch.float64).view(1, D, 1, 1).expand(B, D, H, W)
    gt = 480 + 440 * torch.rand(B, H, W, generator=gen, dtype=torch.float64)
    valid = torch.rand(B, H, W, generator=gen) > 0.3
    return prob, hyp.contiguous(), gt, valid


@pytest.mark.parametrize("iterations, eps", [(10, 1.0), (3, 0.5), (1, 2.0)])
def test_ot_loss_matches_multiplicative_sinkhorn(iterations: int, eps: float) -> None:
    prob, hyp, gt, valid = _stage()
    got = ot_stage_loss(prob, hyp, gt, valid, iterations, eps)
    costs = []
    for b, y, x in valid.nonzero().tolist():
        target = np.zeros(prob.shape[1])
        target[int(np.argmin(np.abs(hyp[b, :, y, x].numpy() - gt[b, y, x].item())))] = 1
        costs.append(_sinkhorn_numpy(prob[b, :, y, x].numpy(), target, iterations, eps))
    assert got.item() == pytest.approx(float(np.mean(costs)), rel=1e-10)


def test_ot_loss_is_small_for_the_target_and_has_gradients() -> None:
    prob, hyp, gt, valid = _stage()
    index = (hyp - gt.unsqueeze(1)).abs().argmin(1)
    onehot = torch.nn.functional.one_hot(index, prob.shape[1]).permute(0, 3, 1, 2).double()
    assert ot_stage_loss(onehot, hyp, gt, valid, 10, 1.0).item() < 1e-6
    logits = torch.randn_like(prob, requires_grad=True)
    loss = ot_stage_loss(torch.softmax(logits, 1), hyp, gt, valid, 10, 1.0)
    assert loss.item() > 0.1
    loss.backward()
    assert logits.grad is not None and logits.grad.abs().sum() > 0


def test_ot_loss_without_valid_pixels_is_zero() -> None:
    prob, hyp, gt, valid = _stage()
    logits = torch.zeros_like(prob, requires_grad=True)
    loss = ot_stage_loss(torch.softmax(logits, 1), hyp, gt, torch.zeros_like(valid), 10, 1.0)
    assert loss.item() == 0.0
    loss.backward()


def test_pixel_wise_loss_is_the_per_sample_mean_cross_entropy() -> None:
    prob, hyp, gt, valid = _stage()
    got = pixel_wise_loss(prob, hyp, gt, valid)
    index = (hyp - gt.unsqueeze(1)).abs().argmin(1, keepdim=True)
    ce = -torch.log(prob.gather(1, index).squeeze(1) + 1e-12)
    expected = torch.stack([ce[b][valid[b]].mean() for b in range(2)]).mean()
    torch.testing.assert_close(got, expected)
    uniform = torch.full_like(prob, 1 / prob.shape[1])
    assert pixel_wise_loss(uniform, hyp, gt, valid).item() == pytest.approx(np.log(5))


def test_dds_matches_a_numpy_computation() -> None:
    gen = torch.Generator().manual_seed(4)
    gt = 500 + 300 * torch.rand(2, 6, 8, generator=gen, dtype=torch.float64)
    gt[0, :2] = 0  # invalid ground truth still enters the bin range, as officially
    valid = gt > 0
    filtered = gt + 20 * torch.randn(2, 6, 8, generator=gen, dtype=torch.float64).abs() + 1
    rng = torch.tensor([[425.0, 932.0], [400.0, 1000.0]], dtype=torch.float64)
    got = depth_distribution_similarity(filtered, gt, valid, rng, 47)
    f, g, m = filtered.numpy(), gt.numpy(), valid.numpy()
    scale = 128 / (rng[:, 1] - rng[:, 0]).numpy()[:, None, None]
    lo = min(g.min(), f.mean() - 3 * f.std(ddof=1))
    hi = max(g.max(), f.mean() + 3 * f.std(ddof=1))
    edges = np.linspace(lo, hi, 48)
    expected = 0.0
    for i in range(47):
        inside = m & (g >= edges[i]) & (g < edges[i + 1])
        if inside.any():
            p, q = (f * scale)[inside], (g * scale)[inside]
            expected += np.log(np.mean(p * np.log(q)))
    assert got.item() == pytest.approx(expected, rel=1e-9)
    assert not got.requires_grad


def _fake_output(with_filtered: bool) -> tuple[MVSOutput, object]:
    batch = plane_batch(batch_size=2)
    stages = []
    for stride, D in ((8, 8), (4, 8), (2, 4), (1, 4)):
        h, w = 64 // stride, 64 // stride
        prob = torch.softmax(torch.randn(2, D, h, w), 1)
        hyp = torch.linspace(900, 400, D).view(1, D, 1, 1).expand(2, D, h, w)
        depth = torch.full((2, h, w), 610.0)
        extras = {"depth_filtered": depth + 1} if with_filtered else {}
        stages.append(
            StageOutput(
                depth=depth, confidence=prob.max(1).values, prob=prob, hypotheses=hyp, extras=extras
            )
        )
    return MVSOutput(stages=stages, depth=stages[-1].depth, confidence=stages[-1].confidence), batch


def test_geomvsnet_loss_combines_pw_and_dds() -> None:
    out, batch = _fake_output(True)
    loss = GeoMVSNetLoss(GeoMVSNetLoss.Config(), 4)
    got = loss(out, batch)
    expected = sum(
        0.8 * got.terms[f"pw/stage{s}"] + 0.2 * got.terms[f"dds/stage{s}"] for s in range(1, 5)
    )
    torch.testing.assert_close(got.total, expected)


def test_geomvsnet_loss_needs_the_filtered_depth() -> None:
    out, batch = _fake_output(False)
    with pytest.raises(ValueError, match="depth_filtered"):
        GeoMVSNetLoss(GeoMVSNetLoss.Config(), 4)(out, batch)
    plain = GeoMVSNetLoss(GeoMVSNetLoss.Config(dds_weight=0.0), 4)(out, batch)
    assert set(plain.terms) == {f"pw/stage{s}" for s in range(1, 5)}


@pytest.mark.parametrize("preset", ["mvster", "geomvsnet", "casmvsnet_variance"])
def test_one_training_step_of_each_preset(preset: str) -> None:
    """Train mode at 64x64, B = 2, V = 3: the preset's loss is finite and its gradient
    reaches the feature extractor and every regularizer."""
    torch.manual_seed(0)
    config = load_config(preset)
    net = mvskit.build_network(config).train()
    loss_fn = build_loss(config, net.num_stages)
    batch = plane_batch(batch_size=2, num_views=3)
    result = loss_fn(net(batch), batch)
    assert torch.isfinite(result.total)
    result.total.backward()
    for part in (net.feature, *net.regularizers):
        grads = [p.grad for p in part.parameters() if p.grad is not None]
        assert grads and any(g.abs().sum() > 0 for g in grads), type(part).__name__
