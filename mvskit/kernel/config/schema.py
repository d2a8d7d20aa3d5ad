"""The top-level config schema: a network and, optionally, its training objective.

Component slots hold :class:`~mvskit.kernel.config.choice.ComponentChoice` values; they are
validated against the registry in effect (pass ``context={"registry": r}`` to
``model_validate`` to use another one).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, PlainSerializer, ValidationInfo, model_validator

from mvskit.kernel.config.choice import ComponentChoice
from mvskit.kernel.config.jobs import DataConfig, TrainConfig, context_registry
from mvskit.kernel.errors import ConfigError
from mvskit.kernel.slots import SLOTS, TOP_LEVEL

Choice = Annotated[ComponentChoice, PlainSerializer(ComponentChoice.to_dict, return_type=dict)]


class ModelConfig(BaseModel):
    """A cascade network.

    Attributes:
        num_stages: number of cascade stages (coarse to fine).
        feature: the feature extractor (one for all stages).
        sampler, aggregator, regularizer: per-stage components; any scalar setting may be a
            list with one value per stage.
        head: ``wta`` (winner-take-all, first index on ties) or ``soft_argmax``.
        pad_to_multiple: pad inputs (bottom/right, replicate) to the size multiple the
            components need and crop the outputs back; if false, such inputs are an error.
        train_feature_batches: in training mode, run the feature extractor on ``per_view``
            batches (each view its own BatchNorm statistics, as the official ICG-MVSNet and
            MVSTER training) or on all views ``joint``ly.
        eval_feature_batch_pixels: in eval mode (where BatchNorm is a fixed affine map, so
            batching is exact) images go through the extractor in batches of at most this
            many pixels (at least one image): small inputs run all views of all samples at
            once; large ones run image by image, which on CPU is faster at those sizes and
            keeps the full-resolution pyramid levels of only one image alive.
    """

    model_config = ConfigDict(extra="forbid", frozen=True, arbitrary_types_allowed=True)

    num_stages: int = Field(4, ge=1)
    feature: Choice
    sampler: Choice
    aggregator: Choice
    regularizer: Choice
    head: Literal["wta", "soft_argmax"] = "wta"
    pad_to_multiple: bool = True
    train_feature_batches: Literal["per_view", "joint"] = "per_view"
    eval_feature_batch_pixels: int = Field(2**18, ge=1)

    @model_validator(mode="before")
    @classmethod
    def _resolve_components(cls, data: Any, info: ValidationInfo) -> Any:
        if not isinstance(data, dict):
            return data
        registry = context_registry(info)
        data = dict(data)
        stages = data.get("num_stages", cls.model_fields["num_stages"].default)
        if not isinstance(stages, int) or isinstance(stages, bool) or stages < 1:
            # one problem, not one per component the stage count would size
            raise ConfigError(
                f"model.num_stages: {stages!r} is not a number of cascade stages "
                f"(expected an integer >= 1, e.g. 4)"
            )
        for slot in SLOTS:
            if slot.name in data:
                data[slot.name] = ComponentChoice.parse(
                    data[slot.name],
                    slot.kind,
                    where=slot.where,
                    registry=registry,
                    num_stages=stages if slot.per_stage else None,
                )
        return data


class Config(BaseModel):
    """A complete mvskit config (what presets, run folders and checkpoints store)."""

    model_config = ConfigDict(extra="forbid", frozen=True, arbitrary_types_allowed=True)

    name: str | None = None
    description: str | None = None
    model: ModelConfig
    loss: Choice | None = None
    fusion: Choice | None = None
    train: TrainConfig | None = None
    data: DataConfig | None = None

    @model_validator(mode="before")
    @classmethod
    def _resolve_components(cls, data: Any, info: ValidationInfo) -> Any:
        if not isinstance(data, dict):
            return data
        parsed = {
            key: ComponentChoice.parse(data[key], kind, where=key, registry=context_registry(info))
            for key, kind in TOP_LEVEL.items()
            if data.get(key) is not None
        }
        return {**data, **parsed}
