"""Optimisers from the ``train.optimizer`` config."""

from __future__ import annotations

from collections.abc import Iterable

import torch
from torch import nn

from mvskit.kernel.config.jobs import AdamConfig, AdamWConfig, OptimizerConfig, SGDConfig

#: Each optimiser config and the torch class it configures: every field of the config but
#: ``type`` is the keyword argument of that name (a test checks that the class takes it).
OPTIMIZERS: dict[type, type[torch.optim.Optimizer]] = {
    AdamConfig: torch.optim.Adam,
    AdamWConfig: torch.optim.AdamW,
    SGDConfig: torch.optim.SGD,
}


def build_optimizer(
    config: OptimizerConfig, params: Iterable[nn.Parameter], lr: float | None = None
) -> torch.optim.Optimizer:
    """The optimiser of ``config`` over ``params`` (in the given order), with ``lr``
    replacing the configured one when given (after lr scaling)."""
    for kind, optimizer in OPTIMIZERS.items():
        if isinstance(config, kind):
            settings = config.model_dump(exclude={"type"})
            if lr is not None:
                settings["lr"] = lr
            return optimizer(list(params), **settings)
    raise TypeError(f"unknown optimizer config {type(config).__name__}")
