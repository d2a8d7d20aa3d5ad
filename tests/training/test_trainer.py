"""The trainer's step: micro-batch accumulation, clipping, errors; batch splitting."""

from __future__ import annotations

import math

import pytest
import torch

from mvskit import CascadeMVSNet, load_config
from mvskit.training.batching import concat_batches, split_batch
from mvskit.training.run import build_loss
from mvskit.training.trainer import Trainer
from tests.training.helpers import RandomScenes


def _trainer(*overrides: str, device: str = "cpu") -> Trainer:
    cfg = load_config("icg_mvsnet", ["train.batch_size=2", *overrides])
    torch.manual_seed(0)
    net = CascadeMVSNet(cfg)
    loss = build_loss(cfg, net.num_stages)
    return Trainer(net, loss, cfg.train, steps_per_epoch=10, total_steps=10, device=device)


def _grads(trainer: Trainer) -> dict[str, torch.Tensor]:
    return {k: p.grad.clone() for k, p in trainer.network.named_parameters() if p.grad is not None}


def test_split_and_concat_round_trip() -> None:
    ds = RandomScenes(3)
    batch = concat_batches([ds[i] for i in range(3)])
    assert batch.batch_size == 3 and batch.meta["scan"] == ["s0", "s1", "s2"]
    parts = split_batch(batch, 2)
    assert [p.batch_size for p in parts] == [2, 1]
    assert parts[1].meta["scan"] == ["s2"]
    again = concat_batches(parts)
    assert torch.equal(again.images, batch.images) and torch.equal(again.mask, batch.mask)


def test_micro_batches_accumulate_the_mean_gradient() -> None:
    ds = RandomScenes(2)
    a, b = ds[0], ds[1]
    both = concat_batches([a, b])
    acc = _trainer("train.micro_batch_size=1")
    loss, _, n = acc.backward(both)
    g = _grads(acc)
    single = _trainer("train.batch_size=1")
    l_a, _, _ = single.backward(a)
    g_a = _grads(single)
    l_b, _, _ = single.backward(b)
    g_b = _grads(single)
    assert n == 2 and loss.item() == pytest.approx((l_a + l_b).item(), rel=1e-6)
    for key, value in g.items():
        torch.testing.assert_close(value, (g_a[key] + g_b[key]) / 2, rtol=1e-4, atol=1e-7)


def test_gradient_clipping() -> None:
    t = _trainer("train.grad_clip=0.01")
    result = t.train_step(concat_batches([RandomScenes(2)[i] for i in range(2)]))
    assert result.grad_norm is not None and result.grad_norm > 0.01
    total = torch.sqrt(
        sum(p.grad.pow(2).sum() for p in t.network.parameters() if p.grad is not None)
    )
    assert total.item() <= 0.01 * (1 + 1e-4)
    assert t.step == 1 and result.lr == pytest.approx(0.002 / 3)


def test_wrong_batch_size_is_named() -> None:
    t = _trainer()
    with pytest.raises(ValueError, match="has 1 samples, expected 2 per process"):
        t.train_step(RandomScenes(1)[0])


def test_non_finite_loss_stops_with_the_terms() -> None:
    t = _trainer()
    batch = concat_batches([RandomScenes(2)[i] for i in range(2)])
    batch.images[:] = float("nan")
    with pytest.raises(FloatingPointError, match="loss is nan at step 1"):
        t.train_step(batch)


def test_validation_targets_follow_a_strided_final_stage() -> None:
    from mvskit.training.validate import final_target

    batch = RandomScenes(1, size=(8, 12))[0]
    gt, mask = final_target(batch, torch.zeros(1, 4, 6))
    assert torch.equal(gt, batch.depth[:, ::2, ::2]) and torch.equal(mask, batch.mask[:, ::2, ::2])
    gt, _ = final_target(batch, torch.zeros(1, 8, 12))
    assert torch.equal(gt, batch.depth)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_a_step_on_cuda() -> None:
    """The step's bookkeeping (sums over micro-batches, the sample count) stays on the
    device: a CPU tensor among them made torch.stack fail on CUDA."""
    t = _trainer(device="cuda")
    result = t.train_step(concat_batches([RandomScenes(2)[i] for i in range(2)]))
    assert result.samples == 2 and math.isfinite(result.loss)
