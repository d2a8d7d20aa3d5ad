"""What every registrable component has in common."""

from __future__ import annotations

from collections.abc import Callable
from enum import StrEnum
from typing import TYPE_CHECKING, Any, ClassVar

from mvskit.kernel.settings import ComponentConfig

if TYPE_CHECKING:
    from torch import Tensor, nn

    from mvskit.kernel.records import StageContext, StageOutput


class ComponentKind(StrEnum):
    """The kinds of components the registry knows."""

    FEATURE_EXTRACTOR = "feature_extractor"
    DEPTH_SAMPLER = "depth_sampler"
    COST_AGGREGATOR = "cost_aggregator"
    REGULARIZER = "regularizer"
    FUSER = "fuser"
    LOSS = "loss"


class ContextKey(str):
    """A name of what a stage component may read from the previous stage:
    ``previous.<field>`` for a field of :class:`~mvskit.kernel.records.StageOutput`
    (depth, confidence, prob, hypotheses, logits, cost) or ``previous.extras.<key>``.

    A ``str``, so plain strings compare equal; constructing one checks the name.
    """

    FIELDS: ClassVar[tuple[str, ...]] = (
        "depth",
        "confidence",
        "prob",
        "hypotheses",
        "logits",
        "cost",
    )

    def __new__(cls, value: str) -> ContextKey:
        head, _, rest = str(value).partition(".")
        ok = head == "previous" and (
            rest in cls.FIELDS
            or (rest.startswith("extras.") and rest[len("extras.") :].isidentifier())
        )
        if not ok:
            raise ValueError(
                f"unknown context item {value!r}: expected previous.<field> with field one of "
                f"{', '.join(cls.FIELDS)}, or previous.extras.<key>"
            )
        return super().__new__(cls, value)

    @classmethod
    def field(cls, name: str) -> ContextKey:
        """``previous.<name>``: a field of the previous stage's output."""
        return cls(f"previous.{name}")

    @classmethod
    def extra(cls, key: str) -> ContextKey:
        """``previous.extras.<key>``: a tensor a component of the previous stage provides."""
        return cls(f"previous.extras.{key}")


PREVIOUS_DEPTH = ContextKey.field("depth")
PREVIOUS_CONFIDENCE = ContextKey.field("confidence")
PREVIOUS_PROB = ContextKey.field("prob")
PREVIOUS_HYPOTHESES = ContextKey.field("hypotheses")
PREVIOUS_LOGITS = ContextKey.field("logits")
#: Provided where the previous stage's aggregator shares a cost volume (``cost_spec``).
PREVIOUS_COST = ContextKey.field("cost")

#: What every stage after the first provides, whatever its components.
ALWAYS_PROVIDED: frozenset[ContextKey] = frozenset(
    {PREVIOUS_DEPTH, PREVIOUS_CONFIDENCE, PREVIOUS_PROB, PREVIOUS_HYPOTHESES, PREVIOUS_LOGITS}
)


class Component:
    """Mixin of registrable components.

    A component class sets ``Config`` to its :class:`ComponentConfig` subclass; the
    component's registry name is ``Config``'s ``type`` literal, and its kind comes from the
    interface it implements.
    """

    kind: ClassVar[ComponentKind]
    Config: ClassVar[type[ComponentConfig]]

    #: Settings the conformance suite (:mod:`mvskit.testing.conformance`) builds the
    #: component with in its tiny network, e.g. per-stage values for 4 stages (default:
    #: the config's defaults).
    test_config: ClassVar[dict[str, Any]] = {}

    @property
    def requires(self) -> frozenset[ContextKey]:
        """Items of :class:`~mvskit.kernel.records.StageContext` this component reads
        beyond the always-present ones (:data:`ALWAYS_PROVIDED` at later stages), e.g.
        ``PREVIOUS_COST`` or ``ContextKey.extra("depth_filtered")``. Assembly checks them
        against what the previous stage provides before any forward pass. Override it
        (as a property) where the needs follow from the config."""
        return frozenset()

    @property
    def provides(self) -> frozenset[str]:
        """Keys this component adds to :attr:`StageOutput.extras` through
        :meth:`stage_extras`; later stages may require them as
        ``ContextKey.extra(key)``."""
        return frozenset()

    def shared_modules(self) -> dict[str, Callable[[], nn.Module]]:
        """Modules this component shares with other components (of any stage), by key,
        with the factory that builds one. The network builds each key once, owns it
        (state-dict prefix ``shared.<key>.``) and hands it to every component at run
        time as ``ctx.shared[key]``. Default: none."""
        return {}

    def stage_extras(self, output: StageOutput, ctx: StageContext) -> dict[str, Tensor]:
        """Extra per-stage tensors computed after the depth head (default: none).

        Called for the stage's sampler, aggregator and regularizer, in that order; the
        result is merged into ``output.extras``. Must return exactly :attr:`provides`.
        """
        return {}

    @classmethod
    def component_name(cls) -> str:
        return cls.Config.component_name()
