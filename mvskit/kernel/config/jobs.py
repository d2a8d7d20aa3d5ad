"""The ``train:`` section of a config: optimiser, learning-rate schedule and the loop.

Batch semantics: ``batch_size`` is the **global** batch, the number of samples behind one
optimiser step, whatever the number of processes. Each of ``W`` processes takes
``batch_size / W`` samples per step, split into forward passes of ``micro_batch_size``
(gradient accumulation); the gradient is the mean over the global batch. The learning
rate is the one for ``batch_size``; ``lr_scaling`` rescales it when ``batch_size``
differs from the ``reference_batch_size`` the recipe was tuned for.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, model_validator

from mvskit.kernel.registry import Registry, get_registry


def context_registry(info: ValidationInfo) -> Registry:
    """The registry a config is validated against: ``context={"registry": r}`` of
    ``model_validate``, else the registry of the installed plugins."""
    registry = (info.context or {}).get("registry")
    return registry if isinstance(registry, Registry) else get_registry()


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class _AdamSettings(_Section):
    """What Adam and AdamW share; each sets its own ``type`` and defaults of ``lr`` and
    ``weight_decay`` (the fields keep this order in both)."""

    type: Literal["adam", "adamw"]
    lr: float = Field(gt=0)
    betas: tuple[float, float] = (0.9, 0.999)
    eps: float = Field(default=1e-8, gt=0)
    weight_decay: float = Field(ge=0)


class AdamConfig(_AdamSettings):
    """``torch.optim.Adam`` (the official cascade recipes)."""

    type: Literal["adam"] = "adam"
    lr: float = Field(default=0.002, gt=0)
    weight_decay: float = Field(default=0.0, ge=0)
    amsgrad: bool = False


class AdamWConfig(_AdamSettings):
    """``torch.optim.AdamW`` (decoupled weight decay)."""

    type: Literal["adamw"] = "adamw"
    lr: float = Field(default=0.001, gt=0)
    weight_decay: float = Field(default=0.01, ge=0)


class SGDConfig(_Section):
    """``torch.optim.SGD``."""

    type: Literal["sgd"] = "sgd"
    lr: float = Field(default=0.01, gt=0)
    momentum: float = Field(default=0.9, ge=0)
    nesterov: bool = False
    weight_decay: float = Field(default=0.0, ge=0)


OptimizerConfig = Annotated[AdamConfig | AdamWConfig | SGDConfig, Field(discriminator="type")]


class WarmupMultiStepConfig(_Section):
    """Warm-up, then the lr multiplied by ``gamma`` at each milestone; stepped every
    iteration (the official ``WarmupMultiStepLR`` of ICG-MVSNet, MVSTER, GeoMVSNet).

    ``milestones`` are in epochs (converted to iterations with the epoch length; fractions
    allowed). During the first ``warmup_iters`` iterations the factor rises linearly from
    ``warmup_factor`` to 1 (``linear``) or stays at ``warmup_factor`` (``constant``).
    """

    type: Literal["warmup_multistep"] = "warmup_multistep"
    milestones: list[float] = Field(default_factory=list)
    gamma: float = Field(default=0.1, gt=0)
    warmup_iters: int = Field(default=500, ge=0)
    warmup_factor: float = Field(default=1.0 / 3.0, gt=0)
    warmup_method: Literal["linear", "constant"] = "linear"

    @model_validator(mode="after")
    def _sorted(self) -> WarmupMultiStepConfig:
        if list(self.milestones) != sorted(self.milestones):
            raise ValueError(f"milestones must be increasing, got {self.milestones}")
        return self


class CosineConfig(_Section):
    """Linear warm-up, then cosine decay to ``min_factor`` times the lr at the last step."""

    type: Literal["cosine"] = "cosine"
    warmup_iters: int = Field(default=0, ge=0)
    warmup_factor: float = Field(default=1.0 / 3.0, gt=0)
    min_factor: float = Field(default=0.0, ge=0)


class OneCycleConfig(_Section):
    """``torch.optim.lr_scheduler.OneCycleLR`` over the whole run (peak = the lr)."""

    type: Literal["onecycle"] = "onecycle"
    pct_start: float = Field(default=0.3, gt=0, lt=1)
    div_factor: float = Field(default=25.0, gt=0)
    final_div_factor: float = Field(default=1e4, gt=0)
    anneal_strategy: Literal["cos", "linear"] = "cos"


class ConstantConfig(_Section):
    """A constant learning rate."""

    type: Literal["constant"] = "constant"


ScheduleConfig = Annotated[
    WarmupMultiStepConfig | CosineConfig | OneCycleConfig | ConstantConfig,
    Field(discriminator="type"),
]


class TrainConfig(_Section):
    """How to train a network.

    Attributes:
        epochs: passes over the training set.
        max_steps: stop after this many optimiser steps in total, or at the end of
            ``epochs``, whichever comes first (``None``: run all epochs).
        batch_size: global batch (samples per optimiser step over all processes).
        micro_batch_size: samples per forward pass in each process (``None``: the whole
            per-process share, ``batch_size / world_size``).
        optimizer, schedule: see the classes above (without a ``type``: ``adam`` and
            ``warmup_multistep``).
        lr_scaling: ``linear`` or ``sqrt`` scales the lr by ``batch_size /
            reference_batch_size`` (or its square root); ``none`` uses it as given.
        reference_batch_size: the global batch the lr was tuned for.
        grad_clip: clip the global gradient L2 norm to this value (``None``: no clipping).
        amp: mixed precision on CUDA (ignored on CPU, with a notice); ``amp_dtype`` picks
            float16 (with loss scaling) or bfloat16.
        seed: seeds Python, NumPy and torch; the data order of epoch ``e`` is a function of
            ``seed`` and ``e`` only.
        deterministic: deterministic kernels (``torch.use_deterministic_algorithms``);
            with it a resumed run equals an uninterrupted one on CPU.
        checkpoint_every: write a checkpoint every this many steps (0: only at epoch ends
            and at the end); ``keep_checkpoints`` step checkpoints are kept.
        log_every: steps between log rows (CSV, TensorBoard).
        validate_every: run validation every this many epochs, at the epoch's end, when a
            validation set is given (0: never); ``val_thresholds`` are the X of the
            reported tde(X) (percentage of pixels with an error above X, dataset units).
        val_batch_size: samples per validation forward pass in each process.
        num_workers: data-loading worker processes per training process.
        find_unused_parameters: let data parallelism tolerate parameters that get no
            gradient in a step (needed by networks with branches the loss ignores).
        gradient_checkpointing: parts of the network (``features``, ``regularizers``)
            whose activations the backward recomputes instead of keeping: less memory,
            more time, the same gradients and BatchNorm statistics.
    """

    epochs: int = Field(default=15, ge=1)
    max_steps: int | None = Field(default=None, ge=1)
    batch_size: int = Field(default=4, ge=1)
    micro_batch_size: int | None = Field(default=None, ge=1)
    optimizer: OptimizerConfig = AdamConfig()
    schedule: ScheduleConfig = WarmupMultiStepConfig()
    lr_scaling: Literal["none", "linear", "sqrt"] = "none"
    reference_batch_size: int | None = Field(default=None, ge=1)
    grad_clip: float | None = Field(default=None, gt=0)
    amp: bool = False
    amp_dtype: Literal["float16", "bfloat16"] = "float16"
    seed: int = 0
    deterministic: bool = False
    checkpoint_every: int = Field(default=1000, ge=0)
    keep_checkpoints: int = Field(default=3, ge=1)
    log_every: int = Field(default=10, ge=1)
    validate_every: int = Field(default=1, ge=0)
    val_thresholds: list[float] = Field(default_factory=lambda: [1.0, 2.0, 4.0, 8.0, 16.0])
    val_batch_size: int = Field(default=1, ge=1)
    num_workers: int = Field(default=1, ge=0)
    find_unused_parameters: bool = False
    #: the parts of ``mvskit.network.cascade.CHECKPOINT_PARTS`` (a test checks they agree)
    gradient_checkpointing: list[Literal["features", "regularizers"]] = Field(default_factory=list)

    @model_validator(mode="before")
    @classmethod
    def _default_types(cls, data: Any) -> Any:
        if isinstance(data, dict):
            data = dict(data)
            for key, default in (("optimizer", "adam"), ("schedule", "warmup_multistep")):
                value = data.get(key)
                if isinstance(value, dict) and "type" not in value:
                    data[key] = {"type": default, **value}
        return data

    @model_validator(mode="after")
    def _scaling_reference(self) -> TrainConfig:
        if self.lr_scaling != "none" and self.reference_batch_size is None:
            raise ValueError(
                f"train.lr_scaling {self.lr_scaling!r} needs train.reference_batch_size (the "
                "global batch the learning rate was tuned for); without it nothing is scaled"
            )
        return self

    def per_process_batch(self, world_size: int) -> int:
        """Samples each of ``world_size`` processes takes per step."""
        if self.batch_size % world_size:
            raise ValueError(
                f"train.batch_size {self.batch_size} (the global batch) is not divisible "
                f"by the {world_size} processes"
            )
        return self.batch_size // world_size

    def micro_batches(self, world_size: int) -> tuple[int, int]:
        """``(micro_batch_size, accumulation steps)`` per process."""
        share = self.per_process_batch(world_size)
        micro = self.micro_batch_size or share
        if share % micro:
            raise ValueError(
                f"train.micro_batch_size {micro} does not divide the per-process batch "
                f"{share} (batch_size {self.batch_size} over {world_size} processes)"
            )
        return micro, share // micro

    def scaled_lr(self) -> float:
        """The learning rate after ``lr_scaling``."""
        lr = self.optimizer.lr
        if self.lr_scaling == "none":
            return lr
        assert self.reference_batch_size is not None  # checked on construction
        ratio = self.batch_size / self.reference_batch_size
        return lr * (ratio if self.lr_scaling == "linear" else math.sqrt(ratio))


class DataConfig(_Section):
    """Which datasets ``mvskit train`` reads from ``--data`` (see ``docs/data.md`` for the
    layouts and their options).

    Attributes:
        kind: the layout (``mvsnet``, ``dtu_train``, ``dtu_test``, ``blendedmvs``,
            ``tanks``) or ``auto`` to detect it.
        options: dataset options for every split (``num_views``, ``interval_scale``,
            ``resize``, ...).
        train: options of the training set only (e.g. ``scans``, augmentation:
            ``random_sources``, ``color_jitter``, ``scale_range``).
        val: options of the validation set, read from the same folder (or from
            ``--val-data``); ``None``: validate only when ``--val-data`` is given.
    """

    kind: str = "auto"
    options: dict[str, Any] = Field(default_factory=dict)
    train: dict[str, Any] = Field(default_factory=dict)
    val: dict[str, Any] | None = None

    @model_validator(mode="after")
    def _known_options(self, info: ValidationInfo) -> DataConfig:
        if self.kind == "auto":
            return self
        datasets = context_registry(info).datasets()
        if self.kind not in datasets:
            raise ValueError(
                f"unknown dataset kind {self.kind!r} (known: {', '.join(datasets)}, auto)"
            )
        valid = set(datasets[self.kind].options())
        for where, opts in (("options", self.options), ("train", self.train), ("val", self.val)):
            unknown = sorted(set(opts or {}) - valid)
            if unknown:
                raise ValueError(
                    f"data.{where}: unknown option(s) {', '.join(unknown)} for dataset "
                    f"{self.kind!r}; valid: {', '.join(sorted(valid))}"
                )
        return self

    def split_options(self, split: str) -> dict[str, Any]:
        """The options of ``split`` (``train`` or ``val``): ``options`` updated by the
        split's own."""
        own = self.train if split == "train" else (self.val or {})
        return {**self.options, **own}
