"""Comparison specs: one base config, variants that each change it by a few overrides.

```yaml
name: icg_modules
description: ICG-MVSNet's two modules against their plain counterparts
base: icg_mvsnet                  # preset or config file (relative to this file)
set:                              # overrides applied to every variant
  - train.max_steps=300
variants:                         # the first one is the reference of the deltas
  icg: []
  without_ivf: [model.feature.type=mvskit.fpn]
  without_cva: [model.aggregator.type=mvskit.group_correlation, "model.aggregator.groups=[8,8,4,4]"]
seeds: [0]
fuser: {type: mvskit.dynamic_dtu}  # optional: fuse and score point clouds
bench: {repeats: 3}               # forward time and memory at the test image size
statistics: {confidence: 0.95, resamples: 2000, seed: 0}   # the report's intervals
```

A comparison is controlled: every variant trains on the same samples in the same order
with the same seed, number of steps and optimiser, so the only differences are the
overridden settings. Overrides of ``train.*`` or ``data.*`` in a variant are refused
unless ``allow_training_changes: true``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from mvskit.kernel.config import Config, ConfigError, config_differences, dump_config, load_config
from mvskit.kernel.config.choice import _format_validation
from mvskit.kernel.documents import read_mapping
from mvskit.kernel.registry import UnknownComponentError, get_registry

UNCONTROLLED_PREFIXES = ("train.", "data.")


class BenchSpec(BaseModel):
    """Forward benchmark of each trained variant (one fresh process each)."""

    model_config = ConfigDict(extra="forbid")

    enabled: bool = True
    size: tuple[int, int] | None = None  # default: the test images' size
    views: int | None = None  # default: the test samples' views
    threads: int = Field(1, ge=1)
    repeats: int = Field(3, ge=1)


class StatisticsSpec(BaseModel):
    """How the report's intervals are computed (see ``docs/compare.md``)."""

    model_config = ConfigDict(extra="forbid")

    confidence: float = Field(0.95, ge=0.5, lt=1.0)
    resamples: int = Field(2000, ge=100, description="paired-bootstrap resamples")
    seed: int = Field(0, ge=0, description="seed of the bootstrap's random generator")


class ComparisonSpec(BaseModel):
    """A module-swap comparison (see the module docstring)."""

    model_config = ConfigDict(extra="forbid")

    name: str
    description: str = ""
    base: str
    set: list[str] = Field(default_factory=list)
    variants: dict[str, list[str]]
    seeds: list[int] = Field(default_factory=lambda: [0])
    fuser: dict[str, Any] | str | None = None
    bench: BenchSpec = Field(default_factory=BenchSpec)
    statistics: StatisticsSpec = Field(default_factory=StatisticsSpec)
    allow_training_changes: bool = False
    untrained: bool = Field(
        True,
        description="also test the first variant's random initialisation (same seed), "
        "to show what training achieved",
    )
    source: Path | None = Field(None, exclude=True)

    @field_validator("variants")
    @classmethod
    def _some_variants(cls, value: dict[str, list[str]]) -> dict[str, list[str]]:
        if len(value) < 1:
            raise ValueError("needs at least one variant")
        for name in value:
            if not name.replace("_", "").replace("-", "").isalnum():
                raise ValueError(f"variant name {name!r}: use letters, digits, '_' and '-'")
        return value

    @field_validator("seeds")
    @classmethod
    def _some_seeds(cls, value: list[int]) -> list[int]:
        if not value or len(set(value)) != len(value):
            raise ValueError(f"seeds must be a non-empty list of distinct integers, got {value}")
        return value

    @classmethod
    def load(cls, spec: str | Path) -> ComparisonSpec:
        """A spec file, or the name of a comparison a plugin registers (``mvskit
        compare icg_modules``); an existing path wins over a registered name."""
        path = Path(spec)
        if path.exists():
            return cls._load_text(path, path)
        try:
            file = get_registry().comparison(str(spec))
        except UnknownComponentError as exc:
            raise ConfigError(
                f"cannot read comparison spec {spec}: no such file, and {exc}"
            ) from None
        return cls._load_text(file, Path(str(file)))

    @classmethod
    def _load_text(cls, file: Any, path: Path) -> ComparisonSpec:
        data = read_mapping(file, "comparison spec")
        try:
            spec = cls.model_validate(data)
        except ValidationError as exc:
            raise ConfigError(f"{path}: {_format_validation(exc)}") from None
        spec.source = path
        return spec

    def updated(self, **changes: Any) -> ComparisonSpec:
        """A copy with ``changes`` applied and validated again (``model_copy`` does not
        validate)."""
        try:
            spec = type(self).model_validate({**self.model_dump(), **changes})
        except ValidationError as exc:
            raise ConfigError(f"{self.source or self.name}: {_format_validation(exc)}") from None
        spec.source = self.source
        return spec

    def _base_source(self) -> str:
        if self.source is not None:
            candidate = self.source.parent / self.base
            if candidate.is_file():
                return str(candidate)
        return self.base

    def variant_config(self, variant: str, seed: int) -> Config:
        """The resolved config of one variant and seed (errors name the variant)."""
        overrides = [*self.set, *self.variants[variant], f"train.seed={seed}"]
        if not self.allow_training_changes:
            bad = [o for o in self.variants[variant] if o.strip().startswith(UNCONTROLLED_PREFIXES)]
            if bad:
                raise ConfigError(
                    f"variant {variant!r} changes {', '.join(bad)}: a controlled comparison "
                    f"varies the model only (set allow_training_changes: true to allow it)"
                )
        try:
            config = load_config(self._base_source(), overrides)
        except ConfigError as exc:
            raise ConfigError(f"variant {variant!r}: {exc}") from None
        if config.loss is None:
            raise ConfigError(f"variant {variant!r}: the config has no loss: section")
        return config

    def differences(self, variant: str) -> list[str]:
        """Dotted keys whose resolved value differs from the first variant's."""
        first = next(iter(self.variants))
        a = dump_config(self.variant_config(first, self.seeds[0]))
        b = dump_config(self.variant_config(variant, self.seeds[0]))
        return config_differences(a, b)
