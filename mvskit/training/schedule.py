"""Learning-rate schedules, stepped once per optimiser step (iteration).

All schedules are :class:`torch.optim.lr_scheduler.LRScheduler` objects, so their state
goes into checkpoints with ``state_dict()``. Iteration ``k`` (0-based, the ``k``-th
optimiser step) uses ``lr * factor(k)``.
"""

from __future__ import annotations

import bisect
import math

from torch.optim import Optimizer
from torch.optim.lr_scheduler import LRScheduler, OneCycleLR

from mvskit.kernel.config.jobs import (
    ConstantConfig,
    CosineConfig,
    OneCycleConfig,
    ScheduleConfig,
    WarmupMultiStepConfig,
)


class FactorSchedule(LRScheduler):
    """A schedule given by a factor of the base learning rates per iteration."""

    def factor(self, iteration: int) -> float:
        raise NotImplementedError

    def get_lr(self) -> list[float]:  # type: ignore[override]
        f = self.factor(self.last_epoch)
        return [float(base) * f for base in self.base_lrs]


class WarmupSchedule(FactorSchedule):
    """A schedule that warms up over its first ``warmup_iters`` iterations: :meth:`warm` is
    ``warmup_factor (1 - k / warmup_iters) + k / warmup_iters`` at iteration ``k``
    (``warmup_method="linear"``) or ``warmup_factor`` (``"constant"``), and 1 afterwards."""

    def __init__(
        self,
        optimizer: Optimizer,
        warmup_iters: int,
        warmup_factor: float,
        warmup_method: str = "linear",
        last_epoch: int = -1,
    ) -> None:
        if warmup_method not in ("linear", "constant"):
            raise ValueError(f"warmup_method must be 'linear' or 'constant', got {warmup_method!r}")
        self.warmup_iters = warmup_iters
        self.warmup_factor = warmup_factor
        self.warmup_method = warmup_method
        super().__init__(optimizer, last_epoch)

    def warm(self, iteration: int) -> float:
        if iteration >= self.warmup_iters:
            return 1.0
        if self.warmup_method == "constant":
            return self.warmup_factor
        alpha = iteration / self.warmup_iters
        return self.warmup_factor * (1 - alpha) + alpha


class WarmupMultiStepLR(WarmupSchedule):
    """Warm-up (:class:`WarmupSchedule`) then step decay:
    ``factor(k) = warm(k) * gamma ** (number of milestones <= k)``.

    Args:
        milestones: iterations at which the lr is multiplied by ``gamma`` (increasing).
    """

    def __init__(
        self,
        optimizer: Optimizer,
        milestones: list[int],
        gamma: float = 0.1,
        warmup_factor: float = 1.0 / 3.0,
        warmup_iters: int = 500,
        warmup_method: str = "linear",
        last_epoch: int = -1,
    ) -> None:
        if list(milestones) != sorted(milestones):
            raise ValueError(f"milestones must be increasing, got {milestones}")
        self.milestones = [int(m) for m in milestones]
        self.gamma = gamma
        super().__init__(optimizer, warmup_iters, warmup_factor, warmup_method, last_epoch)

    def factor(self, iteration: int) -> float:
        return self.warm(iteration) * self.gamma ** bisect.bisect_right(self.milestones, iteration)


class WarmupCosineLR(WarmupSchedule):
    """Linear warm-up from ``warmup_factor`` (:class:`WarmupSchedule`), then cosine decay
    from 1 to ``min_factor`` at iteration ``total_iters - 1``."""

    def __init__(
        self,
        optimizer: Optimizer,
        total_iters: int,
        warmup_iters: int = 0,
        warmup_factor: float = 1.0 / 3.0,
        min_factor: float = 0.0,
        last_epoch: int = -1,
    ) -> None:
        self.total_iters = total_iters
        self.min_factor = min_factor
        super().__init__(optimizer, warmup_iters, warmup_factor, "linear", last_epoch)

    def factor(self, iteration: int) -> float:
        if iteration < self.warmup_iters:
            return self.warm(iteration)
        span = max(self.total_iters - 1 - self.warmup_iters, 1)
        t = min(max(iteration - self.warmup_iters, 0) / span, 1.0)
        return self.min_factor + (1 - self.min_factor) * 0.5 * (1 + math.cos(math.pi * t))


class ConstantLR(FactorSchedule):
    """Factor 1 throughout."""

    def factor(self, iteration: int) -> float:
        return 1.0


def build_scheduler(
    config: ScheduleConfig, optimizer: Optimizer, *, steps_per_epoch: int, total_steps: int
) -> LRScheduler:
    """The schedule of ``config`` for a run of ``total_steps`` optimiser steps with
    ``steps_per_epoch`` steps per epoch (milestones in epochs become iterations)."""
    # the fields of a config but ``type`` are the keyword arguments of its schedule's class
    settings = config.model_dump(exclude={"type"})
    if isinstance(config, WarmupMultiStepConfig):
        settings["milestones"] = [round(e * steps_per_epoch) for e in config.milestones]
        return WarmupMultiStepLR(optimizer, **settings)
    if isinstance(config, CosineConfig):
        return WarmupCosineLR(optimizer, total_steps, **settings)
    if isinstance(config, OneCycleConfig):
        return OneCycleLR(
            optimizer,
            max_lr=[g["lr"] for g in optimizer.param_groups],
            total_steps=max(total_steps, 2),
            cycle_momentum=False,
            **settings,
        )
    if isinstance(config, ConstantConfig):
        return ConstantLR(optimizer)
    raise TypeError(f"unknown schedule config {type(config).__name__}")
