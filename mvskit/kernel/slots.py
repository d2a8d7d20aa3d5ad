"""The slots of a cascade network: the one table assembly, the config schema, the
generated catalogue and the conformance suite read.

A slot is a key under ``model:`` that holds one component choice. ``per_stage`` slots get
one component instance per stage (their settings may be lists with one value per stage)
and are constructed with ``(config, spec)``, where ``spec`` is an instance of the slot's
typed record of what assembly knows at that point (:mod:`mvskit.kernel.records`); the
feature extractor is constructed once with ``(config, num_stages)``. The order is the order
of construction within a stage.
"""

from __future__ import annotations

from dataclasses import dataclass

from mvskit.kernel.interfaces.component import ComponentKind
from mvskit.kernel.records import AggregatorSpec, RegularizerSpec, StageSpec


@dataclass(frozen=True)
class Slot:
    """One key under ``model:``: its component kind and how assembly builds it."""

    name: str
    kind: ComponentKind
    per_stage: bool
    #: the typed spec the constructor receives besides its config (``None``: the feature
    #: extractor, which receives ``num_stages``)
    spec: type[StageSpec] | None

    @property
    def where(self) -> str:
        """The config path of the slot, e.g. ``model.aggregator``."""
        return f"model.{self.name}"


SLOTS: tuple[Slot, ...] = (
    Slot("feature", ComponentKind.FEATURE_EXTRACTOR, False, None),
    Slot("sampler", ComponentKind.DEPTH_SAMPLER, True, StageSpec),
    Slot("aggregator", ComponentKind.COST_AGGREGATOR, True, AggregatorSpec),
    Slot("regularizer", ComponentKind.REGULARIZER, True, RegularizerSpec),
)

#: Components configured outside ``model:``, at the top of a config.
TOP_LEVEL: dict[str, ComponentKind] = {"loss": ComponentKind.LOSS, "fusion": ComponentKind.FUSER}


def slot(name: str) -> Slot:
    """The slot called ``name`` (``KeyError`` naming the known ones otherwise)."""
    for s in SLOTS:
        if s.name == name:
            return s
    raise KeyError(f"no slot {name!r}; the slots are {', '.join(s.name for s in SLOTS)}")


def slot_of(kind: ComponentKind | str) -> Slot | None:
    """The slot that holds components of ``kind`` (``None`` for fusers and losses)."""
    kind = ComponentKind(kind)
    return next((s for s in SLOTS if s.kind == kind), None)
