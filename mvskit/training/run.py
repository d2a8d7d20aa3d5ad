"""A training run: a config, a training set, an output folder.

:func:`train` seeds, builds the network and loss from the config, trains for
``train.epochs`` (or ``train.max_steps``), validates at epoch ends, logs and writes
checkpoints into the run folder (see :class:`~mvskit.training.checkpoints.RunPaths`), and
resumes from the newest checkpoint when asked. It runs the same way in one process or in
each process of a ``torchrun`` job.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import torch
from torch.utils.data import Dataset

from mvskit.data.workers import unwrap_failures
from mvskit.kernel.config import (
    Config,
    ConfigError,
    config_differences,
    config_to_yaml,
    dump_config,
    load_config,
)
from mvskit.kernel.config.jobs import TrainConfig
from mvskit.kernel.interfaces import Loss
from mvskit.kernel.registry import get_registry
from mvskit.network import CascadeMVSNet
from mvskit.training import distributed as D
from mvskit.training.checkpoints import (
    RunPaths,
    latest_checkpoint,
    prune,
    read_training_checkpoint,
    remove_stale_temporaries,
    write_training_checkpoint,
)
from mvskit.training.data import Collate, default_collate, steps_per_epoch, train_loader, val_loader
from mvskit.training.logs import CSVLog, TensorBoardLog, progress
from mvskit.training.state import (
    kernel_settings,
    rng_state,
    seed_everything,
    set_deterministic,
    set_rng_state,
)
from mvskit.training.trainer import StepResult, Trainer
from mvskit.training.validate import validate
from mvskit.utils.atomic import atomic_write_text

#: ``train.*`` settings a resumed run may change (they do not alter the trajectory).
RESUMABLE_CHANGES = frozenset(
    {
        "epochs",
        "max_steps",
        "checkpoint_every",
        "keep_checkpoints",
        "log_every",
        "num_workers",
        "validate_every",
        "val_batch_size",
    }
)


class TrainingError(ValueError):
    """A run cannot start or continue as asked; the message says why and what to do."""


@dataclass
class TrainResult:
    """What a finished :func:`train` call reports.

    Attributes:
        run: the run folder.
        checkpoint: the final checkpoint (``RUN/model.ckpt``).
        step: optimiser steps done in total.
        epoch: epochs completed.
        validation: the last validation metrics (empty without a validation set).
        history: the steps this call ran.
    """

    run: Path
    checkpoint: Path
    step: int
    epoch: int
    validation: dict[str, float] = field(default_factory=dict)
    history: list[StepResult] = field(default_factory=list)


def build_loss(config: Config, num_stages: int) -> Loss:
    """The config's ``loss:`` component."""
    if config.loss is None:
        raise ConfigError(
            "the config has no 'loss:' section, which training needs "
            "(e.g. loss: {type: icg.cross_entropy})"
        )
    entry = get_registry().get("loss", config.loss.name)
    try:
        return cast(Loss, entry.cls(config.loss.config(), num_stages))  # type: ignore[call-arg]
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"loss ({config.loss.name}): {exc}") from exc


def _check_resumable(stored: dict[str, Any], current: Config, path: Path) -> None:
    differences = config_differences(stored, dump_config(current))
    blocking = [
        d
        for d in differences
        if not (d.startswith("train.") and d.split(".")[1] in RESUMABLE_CHANGES)
    ]
    if blocking:
        raise TrainingError(
            f"cannot resume from {path}: the config differs from the run's in "
            f"{', '.join(blocking)} (a resumed run may only change train."
            f"{{{', '.join(sorted(RESUMABLE_CHANGES))}}}); use the run's config.yaml "
            f"or start a new run with another --out"
        )


def _with_train(config: Config) -> tuple[Config, TrainConfig]:
    tc = config.train or TrainConfig.model_validate({})
    if config.train is None:
        config = load_config({**dump_config(config), "train": tc.model_dump(mode="json")})
    return config, tc


class _Run:
    """The state of one :func:`train` call (split out of it for readability)."""

    def __init__(
        self,
        config: Config,
        train_set: Dataset,
        out: Path,
        *,
        val_set: Dataset | None,
        collate: Collate,
        resume: bool,
        device: str | None,
        show_progress: bool,
        log: Callable[[str], None],
    ) -> None:
        self.dist = D.from_environment()
        self.device = D.resolve_device(device, self.dist)
        D.init_process_group(self.dist, self.device)
        self.config, self.tc = _with_train(config)
        self.paths = RunPaths(Path(out))
        self.train_set, self.val_set, self.collate = train_set, val_set, collate
        self.show_progress = show_progress and self.dist.is_main
        self.log = log if self.dist.is_main else (lambda _msg: None)
        tc = self.tc
        self.per_process = tc.per_process_batch(self.dist.world_size)
        tc.micro_batches(self.dist.world_size)
        n = len(train_set)  # type: ignore[arg-type]
        self.steps_per_epoch = steps_per_epoch(n, tc.batch_size)
        if self.steps_per_epoch == 0:
            raise TrainingError(
                f"the training set has {n} samples, fewer than one global batch "
                f"(train.batch_size {tc.batch_size})"
            )
        full = tc.epochs * self.steps_per_epoch
        self.total_steps = min(full, tc.max_steps) if tc.max_steps else full
        self.checkpoint = self._find_resume(resume)
        D.barrier()  # every process has looked at the folder before rank 0 writes to it

        if tc.amp and self.device.type != "cuda":
            self.log(f"note: train.amp applies on CUDA only; training in float32 on {self.device}")
        set_deterministic(tc.deterministic, self.device)
        seed_everything(tc.seed)
        network = CascadeMVSNet(self.config)
        network.set_gradient_checkpointing(tuple(tc.gradient_checkpointing))
        loss = build_loss(self.config, network.num_stages)
        self.trainer = Trainer(
            network,
            loss,
            tc,
            steps_per_epoch=self.steps_per_epoch,
            total_steps=self.total_steps,
            device=self.device,
            dist=self.dist,
            find_unused_parameters=tc.find_unused_parameters,
        )
        self.epoch, self.epoch_step, self.validated_epoch = 0, 0, -1
        self.validation: dict[str, float] = {}
        self.saved_step = -1
        if self.checkpoint is not None:
            self._restore(self.checkpoint)
            self.saved_step = self.trainer.step
        micro, accumulation = tc.micro_batches(self.dist.world_size)
        self.log(
            f"{n} training samples; global batch {tc.batch_size} = {self.dist.world_size} "
            f"process(es) x {self.per_process} ({accumulation} pass(es) of {micro}); "
            f"{self.steps_per_epoch} steps per epoch, {self.total_steps} in all; lr "
            f"{tc.scaled_lr():g} ({tc.optimizer.type}, {tc.schedule.type}); device {self.device}, "
            f"{torch.get_num_threads()} thread(s)"
        )
        resume_step = self.trainer.step if self.checkpoint is not None else None
        if self.dist.is_main:
            remove_stale_temporaries(self.paths)
            if self._discard_logs:
                for stale in (self.paths.train_csv, self.paths.val_csv):
                    stale.unlink(missing_ok=True)
                shutil.rmtree(self.paths.tensorboard, ignore_errors=True)
            atomic_write_text(self.paths.config, config_to_yaml(self.config))
            self.train_csv = CSVLog(self.paths.train_csv, resume_step)
            self.val_csv = CSVLog(self.paths.val_csv, resume_step)
            self.tb = TensorBoardLog(self.paths.tensorboard, resume_step)
        D.barrier()

    # ------------------------------------------------------------------ resume
    def _find_resume(self, resume: bool) -> Path | None:
        """The checkpoint to resume from. A folder whose run wrote no checkpoint yet (it
        crashed, or was killed, before its first) is not a run to resume: its files
        (``config.yaml``, logs, TensorBoard events) are replaced by a fresh start."""
        checkpoint = self.paths.final.is_file() or bool(self.paths.step_checkpoints())
        if not checkpoint:
            if self.paths.has_run():
                self.log(
                    f"note: {self.paths.root} holds a run that wrote no checkpoint; "
                    f"starting it again from step 0"
                )
            elif resume:
                self.log(f"no checkpoint in {self.paths.root} yet: starting from step 0")
            self._discard_logs = self.paths.has_run()
            return None
        self._discard_logs = False
        if not resume:
            raise TrainingError(
                f"{self.paths.root} already holds a training run with checkpoints; pass "
                f"--resume to continue it, or choose another --out folder"
            )
        return latest_checkpoint(self.paths)

    def _restore(self, path: Path) -> None:
        data = read_training_checkpoint(path)
        _check_resumable(data["config"], self.config, path)
        self.trainer.load_state_dict(data)
        set_rng_state(data["rng"])
        self.epoch = int(data["epoch"])
        self.epoch_step = int(data["epoch_step"])
        self.validated_epoch = int(data.get("validated_epoch", -1))
        self.validation = dict(data.get("validation", {}))
        meta = data.get("meta", {})
        threads = meta.get("threads")
        if threads is not None and threads != torch.get_num_threads():
            self.log(
                f"note: the run used {threads} threads, this process uses "
                f"{torch.get_num_threads()}; results may differ in the last bits"
            )
        self.log(f"resuming from {path} at step {self.trainer.step}")

    # ------------------------------------------------------------------ files
    def _payload(self) -> dict[str, Any]:
        state = self.trainer.state_dict()
        return {
            "config": dump_config(self.config),
            **state,
            "rng": rng_state(),
            "epoch": self.epoch,
            "epoch_step": self.epoch_step,
            "validated_epoch": self.validated_epoch,
            "validation": self.validation,
            "meta": {
                "world_size": self.dist.world_size,
                "threads": torch.get_num_threads(),
                "torch": str(torch.__version__),
                "samples_seen": self.trainer.step * self.tc.batch_size,
                "steps_per_epoch": self.steps_per_epoch,
                # what the model card names as the training data (runs started from
                # Python have no command line to read it from)
                "data": {
                    "train": repr(self.train_set),
                    "val": repr(self.val_set) if self.val_set is not None else None,
                },
            },
        }

    def save(self, final: bool = False) -> Path | None:
        path = self.paths.final if final else self.paths.step_checkpoint(self.trainer.step)
        self.saved_step = self.trainer.step
        if self.dist.is_main:
            write_training_checkpoint(path, self._payload())
            if not final:
                prune(self.paths, self.tc.keep_checkpoints)
        D.barrier()
        return path

    # ------------------------------------------------------------------ loop
    def _validate(self, stop: bool = False) -> None:
        """Validates; ``stop``: at the ``train.max_steps`` stop inside an epoch, not at an
        epoch's end (the log line says which)."""
        if self.val_set is None or not self.tc.validate_every:
            return
        loader = val_loader(
            self.val_set,
            batch_size=self.tc.val_batch_size,
            dist=self.dist,
            num_workers=self.tc.num_workers,
            collate=self.collate,
            seed=self.tc.seed,
        )
        self.validation = validate(
            self.trainer.network,
            loader,
            loss=self.trainer.loss,
            thresholds=self.tc.val_thresholds,
            device=self.device,
        )
        self.validated_epoch = self.epoch
        if self.dist.is_main:
            row = {"step": self.trainer.step, "epoch": self.epoch + 1, **self.validation}
            self.val_csv.write(row)
            self.tb.scalars("val", self.validation, self.trainer.step)
            summary = ", ".join(f"{k} {v:.4g}" for k, v in self.validation.items())
            where = f"epoch {self.epoch + 1} (step {self.trainer.step})"
            if stop:
                where = (
                    f"the train.max_steps stop at step {self.trainer.step} ({self.epoch_step} "
                    f"of the {self.steps_per_epoch} steps of epoch {self.epoch + 1})"
                )
            self.log(f"validation after {where}: {summary}")

    def _log_step(self, r: StepResult, epoch_start: float, epoch_samples: int) -> None:
        if not self.dist.is_main or (r.step % self.tc.log_every and r.step != self.total_steps):
            return
        elapsed = max(time.perf_counter() - epoch_start, 1e-9)
        row = {
            "step": r.step,
            "epoch": self.epoch + 1,
            "lr": r.lr,
            "loss": r.loss,
            **r.terms,
            "samples_per_s": r.samples / max(r.seconds, 1e-9),
            "epoch_samples_per_s": epoch_samples / elapsed,
        }
        if r.grad_norm is not None:
            row["grad_norm"] = r.grad_norm
        self.train_csv.write(row)
        self.tb.scalars("train", {k: v for k, v in row.items() if k not in ("step",)}, r.step)

    def run(self) -> TrainResult:
        history: list[StepResult] = []
        tc = self.tc
        bar = progress(self.total_steps, self.trainer.step, "train", self.show_progress)
        try:
            while self.trainer.step < self.total_steps:
                if self.epoch_step >= self.steps_per_epoch:
                    if self.validated_epoch < self.epoch and self._validation_due():
                        self._validate()
                    if self.saved_step != self.trainer.step:
                        self.save()
                    self.epoch += 1
                    self.epoch_step = 0
                    continue
                loader = train_loader(
                    self.train_set,
                    seed=tc.seed,
                    epoch=self.epoch,
                    per_process_batch=self.per_process,
                    dist=self.dist,
                    skip_batches=self.epoch_step,
                    num_workers=tc.num_workers,
                    collate=self.collate,
                    pin_memory=self.device.type == "cuda",
                )
                start, samples = time.perf_counter(), 0
                for batch in unwrap_failures(loader):
                    r = self.trainer.train_step(batch)
                    self.epoch_step += 1
                    samples += r.samples
                    history.append(r)
                    self._log_step(r, start, samples)
                    bar.set_postfix(
                        epoch=self.epoch + 1,
                        loss=f"{r.loss:.4f}",
                        lr=f"{r.lr:.2e}",
                        samples_s=f"{samples / max(time.perf_counter() - start, 1e-9):.2f}",
                        refresh=False,
                    )
                    bar.update(1)
                    done = self.trainer.step >= self.total_steps
                    # a step that ends the epoch is saved by the epoch's end, after its
                    # validation, so that a resume from it does not validate again
                    ends_epoch = self.epoch_step >= self.steps_per_epoch
                    every = tc.checkpoint_every
                    if every and self.trainer.step % every == 0 and not (done or ends_epoch):
                        self.save()
                    if done:
                        break
        finally:
            bar.close()
        pending = self.validated_epoch < self.epoch and self.val_set is not None
        if pending and self.tc.validate_every:
            self._validate(stop=self.epoch_step < self.steps_per_epoch)
        final = self.save(final=True)
        if self.dist.is_main:
            self.tb.close()
            self.log(f"wrote {final} (step {self.trainer.step})")
        assert final is not None
        return TrainResult(
            run=self.paths.root,
            checkpoint=final,
            step=self.trainer.step,
            epoch=self.epoch + (1 if self.epoch_step >= self.steps_per_epoch else 0),
            validation=self.validation,
            history=history,
        )

    def _validation_due(self) -> bool:
        every = self.tc.validate_every
        return self.val_set is not None and every > 0 and (self.epoch + 1) % every == 0


def train(
    config: Config | str | Path | dict[str, Any],
    train_set: Dataset,
    out: str | Path,
    *,
    val_set: Dataset | None = None,
    collate: Collate = default_collate,
    overrides: list[str] | tuple[str, ...] = (),
    resume: bool = False,
    device: str | None = None,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> TrainResult:
    """Trains the network a config describes on ``train_set``.

    Args:
        config: a :class:`Config`, preset name, YAML path or mapping, with ``loss:`` and
            (optionally, else defaults) ``train:`` sections.
        train_set: a map-style dataset; ``collate`` turns a list of its items into an
            :class:`MVSBatch` (the default accepts items that are MVSBatch objects).
        out: the run folder (created).
        val_set: validation samples, evaluated at epoch ends.
        resume: continue from the newest checkpoint in ``out`` (exactly, on CPU with
            ``train.deterministic``).
        device: ``cpu``, ``cuda`` or ``cuda:N``; default CUDA when available.
        progress: show a progress bar (main process only).

    Returns:
        :class:`TrainResult`.
    """
    if isinstance(config, Config):
        if overrides:
            config = load_config(dump_config(config), list(overrides))
    else:
        config = load_config(config, list(overrides))
    owns_group = not torch.distributed.is_initialized()
    created = not Path(out).exists()
    try:
        with kernel_settings():
            run = _Run(
                config,
                train_set,
                Path(out),
                val_set=val_set,
                collate=collate,
                resume=resume,
                device=device,
                show_progress=progress,
                log=log,
            )
            return run.run()
    except BaseException:
        _discard_unfinished(Path(out), created)
        raise
    finally:
        if owns_group:
            D.shutdown()


def _discard_unfinished(root: Path, created: bool) -> None:
    """Removes the run folder a failed :func:`train` call created, while it holds no
    checkpoint (only its config, logs and TensorBoard events): a failure leaves nothing
    behind. A killed run's folder is replaced by the next start instead."""
    paths = RunPaths(root)
    if not created or not root.is_dir() or paths.final.is_file() or paths.step_checkpoints():
        return
    if D.from_environment().is_main:
        shutil.rmtree(root, ignore_errors=True)
