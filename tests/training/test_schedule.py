"""Learning-rate schedules: the official warm-up formula, milestones, state round trips."""

from __future__ import annotations

import itertools
import math

import pytest
import torch

from mvskit.kernel.config.jobs import (
    AdamConfig,
    AdamWConfig,
    ConstantConfig,
    CosineConfig,
    OneCycleConfig,
    SGDConfig,
    WarmupMultiStepConfig,
)
from mvskit.training.optim import OPTIMIZERS, build_optimizer
from mvskit.training.schedule import WarmupMultiStepLR, build_scheduler


def _opt(lr: float = 0.002) -> torch.optim.Optimizer:
    return torch.optim.Adam([torch.nn.Parameter(torch.zeros(3))], lr=lr)


def _lrs(sched, opt, n: int) -> list[float]:
    out = []
    for _ in range(n):
        out.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    return out


def test_linear_warmup_then_milestones() -> None:
    opt = _opt()
    sched = WarmupMultiStepLR(opt, [600, 800], gamma=0.5, warmup_factor=1 / 3, warmup_iters=500)
    lrs = _lrs(sched, opt, 900)
    for k in (0, 1, 250, 499):
        assert lrs[k] == pytest.approx(0.002 * (1 / 3 + (2 / 3) * k / 500), rel=1e-12)
    assert lrs[500] == lrs[599] == pytest.approx(0.002)
    assert lrs[600] == lrs[799] == pytest.approx(0.001)
    assert lrs[800] == pytest.approx(0.0005)


def test_constant_warmup() -> None:
    opt = _opt(1.0)
    sched = WarmupMultiStepLR(opt, [], warmup_factor=0.1, warmup_iters=3, warmup_method="constant")
    assert _lrs(sched, opt, 5) == pytest.approx([0.1, 0.1, 0.1, 1.0, 1.0])


def test_milestones_in_epochs_become_iterations() -> None:
    opt = _opt(1.0)
    cfg = WarmupMultiStepConfig(milestones=[1, 2.5], gamma=0.5, warmup_iters=0)
    sched = build_scheduler(cfg, opt, steps_per_epoch=4, total_steps=20)
    assert sched.milestones == [4, 10]
    lrs = _lrs(sched, opt, 12)
    assert lrs[3] == 1.0 and lrs[4] == 0.5 and lrs[9] == 0.5 and lrs[10] == 0.25


def test_unsorted_milestones_are_rejected() -> None:
    with pytest.raises(ValueError, match="increasing"):
        WarmupMultiStepConfig(milestones=[3, 1])


def test_cosine_ends_at_min_factor() -> None:
    opt = _opt(1.0)
    cfg = CosineConfig(warmup_iters=2, warmup_factor=0.5, min_factor=0.1)
    sched = build_scheduler(cfg, opt, steps_per_epoch=5, total_steps=10)
    lrs = _lrs(sched, opt, 10)
    assert lrs[0] == 0.5 and lrs[2] == pytest.approx(1.0)
    assert lrs[-1] == pytest.approx(0.1)
    assert all(a >= b for a, b in itertools.pairwise(lrs[2:]))


@pytest.mark.parametrize(
    "cfg",
    [
        WarmupMultiStepConfig(milestones=[1], gamma=0.3, warmup_iters=3),
        CosineConfig(warmup_iters=2),
        OneCycleConfig(),
        ConstantConfig(),
    ],
    ids=lambda c: c.type,
)
def test_state_round_trip_continues_exactly(cfg) -> None:
    opt_a = _opt()
    a = build_scheduler(cfg, opt_a, steps_per_epoch=4, total_steps=12)
    full = _lrs(a, opt_a, 12)
    opt_b = _opt()
    b = build_scheduler(cfg, opt_b, steps_per_epoch=4, total_steps=12)
    first = _lrs(b, opt_b, 5)
    state = b.state_dict()
    opt_c = _opt()
    c = build_scheduler(cfg, opt_c, steps_per_epoch=4, total_steps=12)
    c.load_state_dict(state)
    opt_c.param_groups[0]["lr"] = opt_b.param_groups[0]["lr"]
    assert first + _lrs(c, opt_c, 7) == full
    assert all(math.isfinite(x) and x >= 0 for x in full)


@pytest.mark.parametrize(
    "cfg",
    [
        AdamConfig(lr=0.003, betas=(0.8, 0.99), eps=1e-7, weight_decay=0.1, amsgrad=True),
        AdamWConfig(lr=0.004, betas=(0.7, 0.9), eps=1e-6, weight_decay=0.2),
        SGDConfig(lr=0.05, momentum=0.5, nesterov=True, weight_decay=0.3),
    ],
    ids=lambda c: c.type,
)
def test_every_optimizer_field_reaches_the_optimizer(cfg) -> None:
    opt = build_optimizer(cfg, [torch.nn.Parameter(torch.zeros(3))])
    assert type(opt) is OPTIMIZERS[type(cfg)]
    for name, value in cfg.model_dump(exclude={"type"}).items():
        assert opt.defaults[name] == value, name
    assert build_optimizer(cfg, [torch.nn.Parameter(torch.zeros(3))], lr=0.5).defaults["lr"] == 0.5


@pytest.mark.parametrize(
    "cfg",
    [
        WarmupMultiStepConfig(
            milestones=[1], gamma=0.3, warmup_iters=7, warmup_factor=0.2, warmup_method="constant"
        ),
        CosineConfig(warmup_iters=2, warmup_factor=0.4, min_factor=0.1),
    ],
    ids=lambda c: c.type,
)
def test_every_schedule_field_reaches_the_schedule(cfg) -> None:
    sched = build_scheduler(cfg, _opt(), steps_per_epoch=4, total_steps=12)
    settings = cfg.model_dump(exclude={"type"})
    if "milestones" in settings:
        settings["milestones"] = [4]
    for name, value in settings.items():
        assert getattr(sched, name) == value, name


def test_onecycle_settings_reach_the_schedule() -> None:
    cfg = OneCycleConfig(pct_start=0.4, div_factor=10.0, final_div_factor=100.0)
    sched = build_scheduler(cfg, _opt(0.002), steps_per_epoch=4, total_steps=12)
    assert sched.total_steps == 12
    assert sched.optimizer.param_groups[0]["initial_lr"] == pytest.approx(0.002 / 10.0)
    assert sched.optimizer.param_groups[0]["min_lr"] == pytest.approx(0.002 / 10.0 / 100.0)
