"""Optimisers from the ``train.optimizer`` config."""

from __future__ import annotations

from collections.abc import Iterable

import torch
from torch import nn

from mvskit.kernel.config.jobs import AdamConfig, AdamWConfig, OptimizerConfig, SGDConfig


def build_optimizer(
    config: OptimizerConfig, params: Iterable[nn.Parameter], lr: float | None = None
) -> torch.optim.Optimizer:
    """The optimiser of ``config`` over ``params`` (in the given order), with ``lr``
    replacing the configured one when given (after lr scaling)."""
    lr = config.lr if lr is None else lr
    params = list(params)
    if isinstance(config, AdamConfig):
        return torch.optim.Adam(
            params,
            lr=lr,
            betas=config.betas,
            eps=config.eps,
            weight_decay=config.weight_decay,
            amsgrad=config.amsgrad,
        )
    if isinstance(config, AdamWConfig):
        return torch.optim.AdamW(
            params, lr=lr, betas=config.betas, eps=config.eps, weight_decay=config.weight_decay
        )
    if isinstance(config, SGDConfig):
        return torch.optim.SGD(
            params,
            lr=lr,
            momentum=config.momentum,
            nesterov=config.nesterov,
            weight_decay=config.weight_decay,
        )
    raise TypeError(f"unknown optimizer config {type(config).__name__}")
