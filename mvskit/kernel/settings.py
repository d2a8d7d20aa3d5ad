"""Base class of every component's config schema."""

from __future__ import annotations

import types
import typing
from typing import Any, ClassVar

from pydantic import BaseModel, ConfigDict


class ComponentConfig(BaseModel):
    """A component's validated settings.

    Subclasses declare ``type`` as a ``Literal`` of the component's namespaced name with
    that name as default, e.g. ``type: Literal["icg.cva"] = "icg.cva"``, and their other
    settings as ordinary pydantic fields. Unknown keys are errors. In a network config any
    scalar setting of a per-stage component may also be given as a list with one value per
    stage.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    type: str

    #: Settings that must be the same for all stages even in a per-stage component.
    shared_fields: ClassVar[frozenset[str]] = frozenset()

    @classmethod
    def component_name(cls) -> str:
        field = cls.model_fields.get("type")
        default = None if field is None else field.default
        annotation = None if field is None else field.annotation
        if (
            isinstance(default, str)
            and annotation is not None
            and typing.get_origin(annotation) is typing.Literal
            and typing.get_args(annotation) == (default,)
        ):
            return default
        raise TypeError(
            f"{cls.__qualname__}.type must be declared as "
            f"Literal['<namespace>.<name>'] with that name as its default"
        )

    @classmethod
    def is_sequence_field(cls, name: str) -> bool:
        """Whether a field's own type is a list or tuple (so a list value is not per-stage)."""
        annotation: Any = cls.model_fields[name].annotation
        union = typing.get_origin(annotation) in (typing.Union, types.UnionType)
        candidates = typing.get_args(annotation) if union else (annotation,)
        for cand in candidates:
            origin = typing.get_origin(cand) or cand
            if origin in (list, tuple):
                return True
        return False
