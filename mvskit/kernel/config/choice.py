"""A component chosen by name in a config, validated by that component's own schema."""

from __future__ import annotations

import difflib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, get_args

from pydantic import BaseModel, ValidationError

from mvskit.kernel.errors import ConfigError
from mvskit.kernel.interfaces.component import ComponentKind
from mvskit.kernel.registry import Registry, RegistryError
from mvskit.kernel.settings import ComponentConfig
from mvskit.utils.names import did_you_mean


def _model_at(model: type[BaseModel] | None, loc: Sequence[Any]) -> type[BaseModel] | None:
    """The pydantic model that validates the mapping at ``loc`` below ``model`` (following
    nested model fields, unions of models by their ``type`` tag), or ``None``."""
    for part in loc:
        if model is None or not isinstance(part, str) or part not in model.model_fields:
            return None
        annotation = model.model_fields[part].annotation
        candidates = [a for a in (*get_args(annotation), annotation) if isinstance(a, type)]
        model = next((a for a in candidates if issubclass(a, BaseModel)), None)
    return model


def _format_validation(exc: ValidationError, model: type[BaseModel] | None = None) -> str:
    """One line per problem, ``where: what (expected ...)``; an unknown key gets the
    closest known ones ("did you mean") and the list of keys allowed there."""
    lines: list[str] = []
    for err in exc.errors():
        loc = list(err["loc"])
        where = ".".join(str(p) for p in loc) or "(root)"
        if err["type"] == "extra_forbidden" and loc:
            parent = _model_at(model, loc[:-1])
            known = [k for k in parent.model_fields] if parent is not None else []
            line = f"{where}: unknown key {str(loc[-1])!r}"
            close = difflib.get_close_matches(str(loc[-1]), known, n=2, cutoff=0.6)
            if close:
                line += f" (did you mean {' or '.join(repr(c) for c in close)}?)"
            if known:
                line += f"; the keys allowed there are {', '.join(known)}"
            lines.append(line)
            continue
        value = err.get("input")
        shown = f" (got {value!r})" if not isinstance(value, dict | list) else ""
        lines.append(f"{where}: {err['msg']}{shown}")
    unique = list(dict.fromkeys(lines))
    if len(unique) == 1:
        return unique[0]
    # a config's problems one per line; other callers (no model) keep one line
    return "\n  " + "\n  ".join(unique) if model is not None else "; ".join(unique)


@dataclass(frozen=True)
class ComponentChoice:
    """The validated config of one component slot.

    ``stages`` holds one validated :class:`ComponentConfig` per stage for per-stage slots
    (sampler, aggregator, regularizer) and a single one otherwise. :meth:`to_dict` gives the
    compact form: a setting equal at every stage is written once, others as a list.
    """

    kind: ComponentKind
    name: str
    stages: tuple[ComponentConfig, ...]
    staged: bool

    def config(self, stage: int = 0) -> ComponentConfig:
        return self.stages[stage if self.staged else 0]

    def to_dict(self) -> dict[str, Any]:
        dumps = [c.model_dump(mode="json") for c in self.stages]
        if not self.staged:
            return dumps[0]
        out: dict[str, Any] = {}
        for key in dumps[0]:
            values = [d[key] for d in dumps]
            out[key] = values[0] if all(v == values[0] for v in values) else values
        return out

    @classmethod
    def parse(
        cls,
        raw: Any,
        kind: ComponentKind,
        *,
        where: str,
        registry: Registry,
        num_stages: int | None = None,
    ) -> ComponentChoice:
        """Validates ``raw`` (a mapping with ``type``, or just the type name).

        Args:
            where: the dotted location for error messages, e.g. ``"model.aggregator"``.
            num_stages: for per-stage slots, the number of stages; list values of scalar
                settings then give one value per stage.
        """
        if isinstance(raw, ComponentChoice):
            if raw.kind != kind:
                raise ConfigError(
                    f"{where}: expected a {kind.value}, got the {raw.kind.value} {raw.name}"
                )
            if num_stages is not None and raw.staged and len(raw.stages) != num_stages:
                raise ConfigError(
                    f"{where}: {raw.name} is configured for {len(raw.stages)} stages, "
                    f"the network has {num_stages}"
                )
            return raw
        if isinstance(raw, str):
            raw = {"type": raw}
        if not isinstance(raw, dict):
            raise ConfigError(
                f"{where}: expected a mapping with a 'type' key naming a "
                f"{kind.value}, got {type(raw).__name__}"
            )
        name = raw.get("type")
        if not isinstance(name, str):
            raise ConfigError(f"{where}: missing 'type' (the name of a {kind.value})")
        try:
            entry = registry.get(kind, name)
        except RegistryError as exc:
            raise ConfigError(f"{where}.type: {exc}") from None
        config_cls: type[ComponentConfig] = entry.cls.Config
        unknown = [k for k in raw if k not in config_cls.model_fields]
        if unknown:
            known = sorted(k for k in config_cls.model_fields if k != "type")
            raise ConfigError(
                f"{where}: unknown setting {did_you_mean(unknown, known)} for {name}; "
                f"its settings are: {', '.join(known) or '(none)'}"
            )
        if num_stages is None:
            return cls(kind, name, (cls._validate(config_cls, raw, where),), staged=False)
        per_stage = []
        for key, value in raw.items():
            if not cls._is_per_stage(config_cls, key, value):
                continue
            if key in config_cls.shared_fields:
                raise ConfigError(
                    f"{where}.{key}: this setting of {name} is shared by all "
                    f"stages; give one value, not a list"
                )
            if len(value) != num_stages:
                raise ConfigError(
                    f"{where}.{key}: {len(value)} per-stage values given for "
                    f"{num_stages} stages ({value!r})"
                )
            per_stage.append(key)
        stages = []
        for i in range(num_stages):
            values = {k: (v[i] if k in per_stage else v) for k, v in raw.items()}
            stages.append(cls._validate(config_cls, values, f"{where} (stage {i + 1})"))
        return cls(kind, name, tuple(stages), staged=True)

    @staticmethod
    def _is_per_stage(config_cls: type[ComponentConfig], key: str, value: Any) -> bool:
        if key == "type" or not isinstance(value, list):
            return False
        if config_cls.is_sequence_field(key):
            return bool(value) and all(isinstance(v, list) for v in value)
        return True

    @staticmethod
    def _validate(
        config_cls: type[ComponentConfig], values: dict[str, Any], where: str
    ) -> ComponentConfig:
        try:
            return config_cls.model_validate(values)
        except ValidationError as exc:
            raise ConfigError(
                f"{where} ({values.get('type')}): {_format_validation(exc, config_cls)}"
            ) from None
