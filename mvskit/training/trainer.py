"""One optimiser step at a time: forward, loss, backward, clipping, update, schedule.

The :class:`Trainer` is independent of data loading and files: it takes the per-process
share of one global batch as an :class:`~mvskit.kernel.records.MVSBatch`, splits it into
micro-batches, accumulates their gradients (weighted by their share of the global
batch) and applies one update. Under data parallelism the network is wrapped in
``DistributedDataParallel``, which averages gradients over processes; gradients are
synchronised only on the last micro-batch. BatchNorm layers use the statistics of their
own micro-batch (and, in the feature extractor, of each view, see
``model.train_feature_batches``), as the official recipes do.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import Tensor, nn
from torch.nn.parallel import DistributedDataParallel
from torch.profiler import record_function

from mvskit.kernel.config.jobs import TrainConfig
from mvskit.kernel.interfaces import Loss
from mvskit.kernel.records import MVSBatch
from mvskit.network import CascadeMVSNet
from mvskit.training.batching import prepare_batch, split_batch
from mvskit.training.distributed import DistInfo, all_reduce_sum
from mvskit.training.optim import build_optimizer
from mvskit.training.schedule import build_scheduler


@dataclass
class StepResult:
    """What one optimiser step reports (global-batch means over all processes).

    Attributes:
        step: number of optimiser steps done, this one included.
        loss: the total loss.
        terms: the loss component's named terms.
        lr: learning rate this step used (first parameter group).
        samples: samples of the global batch.
        seconds: wall time of the step in this process.
        grad_norm: global gradient L2 norm before clipping (when clipping is on).
    """

    step: int
    loss: float
    terms: dict[str, float] = field(default_factory=dict)
    lr: float = 0.0
    samples: int = 0
    seconds: float = 0.0
    grad_norm: float | None = None


class Trainer:
    """Optimiser, schedule and mixed precision around a network and a loss.

    Args:
        network: the network (moved to ``device``).
        loss: the loss component.
        config: the ``train:`` section.
        steps_per_epoch: optimiser steps per epoch (milestones of step schedules).
        total_steps: steps of the whole run (cosine and one-cycle schedules).
        device: where to train.
        dist: this process's place in a data-parallel job.
    """

    def __init__(
        self,
        network: CascadeMVSNet,
        loss: Loss,
        config: TrainConfig,
        *,
        steps_per_epoch: int,
        total_steps: int,
        device: torch.device | str = "cpu",
        dist: DistInfo | None = None,
        find_unused_parameters: bool = False,
    ) -> None:
        self.device = torch.device(device)
        self.dist = dist or DistInfo()
        self.config = config
        self.network = network.to(self.device)
        self.loss = loss.to(self.device)
        self.model: nn.Module = self.network
        if self.dist.distributed:
            self.model = DistributedDataParallel(
                self.network,
                device_ids=[self.device.index] if self.device.type == "cuda" else None,
                find_unused_parameters=find_unused_parameters,
            )
        self.micro_batch_size, self.accumulation = config.micro_batches(self.dist.world_size)
        self.optimizer = build_optimizer(
            config.optimizer, self.network.parameters(), lr=config.scaled_lr()
        )
        self.scheduler = build_scheduler(
            config.schedule,
            self.optimizer,
            steps_per_epoch=steps_per_epoch,
            total_steps=total_steps,
        )
        self.amp = config.amp and self.device.type == "cuda"
        self.amp_dtype = torch.float16 if config.amp_dtype == "float16" else torch.bfloat16
        self.scaler = torch.amp.GradScaler(
            "cuda", enabled=self.amp and self.amp_dtype == torch.float16
        )
        self.step = 0

    # ------------------------------------------------------------------ one step
    def _autocast(self) -> contextlib.AbstractContextManager[Any]:
        if not self.amp:
            return contextlib.nullcontext()
        return torch.autocast("cuda", dtype=self.amp_dtype)

    def backward(self, batch: MVSBatch) -> tuple[Tensor, dict[str, Tensor], int]:
        """Zeroes the gradients and accumulates those of ``batch`` (this process's share
        of the global batch).

        Returns:
            ``(loss, terms, samples)`` of this process: sample-weighted sums over its
            micro-batches (not yet averaged), detached.
        """
        self.model.train()
        self.optimizer.zero_grad(set_to_none=True)
        batch = prepare_batch(batch, self.device)
        share = batch.batch_size
        expected = self.config.per_process_batch(self.dist.world_size)
        if share != expected:
            raise ValueError(
                f"a training batch has {share} samples, expected {expected} per process "
                f"(train.batch_size {self.config.batch_size} over "
                f"{self.dist.world_size} processes)"
            )
        chunks = split_batch(batch, self.micro_batch_size)
        loss_sum = torch.zeros((), dtype=torch.float64, device=self.device)
        term_sums: dict[str, Tensor] = {}
        for i, chunk in enumerate(chunks):
            last = i == len(chunks) - 1
            sync = (
                contextlib.nullcontext()
                if last or not isinstance(self.model, DistributedDataParallel)
                else self.model.no_sync()
            )
            with sync:
                with self._autocast():
                    output = self.model(chunk)
                    with record_function("loss"):
                        result = self.loss(output, chunk)
                total = result.total.float()
                if not torch.isfinite(total):
                    raise FloatingPointError(
                        f"the loss is {total.item()} at step {self.step + 1} "
                        f"(terms: { {k: float(v) for k, v in result.terms.items()} })"
                    )
                weight = chunk.batch_size / share
                scaled = total if len(chunks) == 1 else total * weight
                self.scaler.scale(scaled).backward()
            n = chunk.batch_size
            loss_sum += total.detach().double() * n
            for key, value in result.terms.items():
                term_sums[key] = term_sums.get(key, 0) + value.detach().double() * n
        return loss_sum, term_sums, share

    def apply_gradients(self) -> tuple[float, float | None]:
        """Clips, updates the weights and advances the schedule.

        Returns:
            ``(lr used, gradient norm before clipping or None)``.
        """
        lr = float(self.optimizer.param_groups[0]["lr"])
        norm = None
        if self.config.grad_clip is not None:
            self.scaler.unscale_(self.optimizer)
            total = torch.nn.utils.clip_grad_norm_(self.network.parameters(), self.config.grad_clip)
            norm = float(total)
        self.scaler.step(self.optimizer)
        self.scaler.update()
        self.scheduler.step()
        self.step += 1
        return lr, norm

    def train_step(self, batch: MVSBatch) -> StepResult:
        """One optimiser step on this process's share of a global batch."""
        start = time.perf_counter()
        loss_sum, term_sums, n = self.backward(batch)
        lr, norm = self.apply_gradients()
        keys = sorted(term_sums)
        count_t = torch.tensor(float(n), dtype=torch.float64, device=self.device)
        packed = all_reduce_sum(torch.stack([loss_sum, *(term_sums[k] for k in keys), count_t]))
        count = float(packed[-1])
        values = (packed[:-1] / count).tolist()
        if norm is not None and not math.isfinite(norm):
            norm = float("nan")
        return StepResult(
            step=self.step,
            loss=values[0],
            terms=dict(zip(keys, values[1:])),
            lr=lr,
            samples=int(count),
            seconds=time.perf_counter() - start,
            grad_norm=norm,
        )

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict[str, Any]:
        """Weights, optimiser, schedule, loss scaler and step (no RNG, see ``state``)."""
        return {
            "model": self.network.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "scaler": self.scaler.state_dict(),
            "step": self.step,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.network.load_state_dict(state["model"], strict=True)
        self.optimizer.load_state_dict(state["optimizer"])
        self.scheduler.load_state_dict(state["scheduler"])
        if state.get("scaler"):
            self.scaler.load_state_dict(state["scaler"])
        self.step = int(state["step"])
