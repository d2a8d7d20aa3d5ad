"""What every registrable component has in common."""

from __future__ import annotations

from enum import StrEnum
from typing import TYPE_CHECKING, Any, ClassVar

from mvskit.kernel.settings import ComponentConfig

if TYPE_CHECKING:
    from torch import Tensor

    from mvskit.kernel.records import StageContext, StageOutput


class ComponentKind(StrEnum):
    """The kinds of components the registry knows."""

    FEATURE_EXTRACTOR = "feature_extractor"
    DEPTH_SAMPLER = "depth_sampler"
    COST_AGGREGATOR = "cost_aggregator"
    REGULARIZER = "regularizer"
    FUSER = "fuser"
    LOSS = "loss"


class Component:
    """Mixin of registrable components.

    A component class sets ``Config`` to its :class:`ComponentConfig` subclass; the
    component's registry name is ``Config``'s ``type`` literal, and its kind comes from the
    interface it implements.
    """

    kind: ClassVar[ComponentKind]
    Config: ClassVar[type[ComponentConfig]]

    #: Items of :class:`~mvskit.kernel.records.StageContext` the component reads, beyond the
    #: always-present ones. Values: ``"previous.cost"``, ``"previous.prob"``,
    #: ``"previous.extras.<key>"``. Assembly checks them before any forward pass.
    requires: frozenset[str] = frozenset()

    #: Settings the conformance suite (:mod:`mvskit.testing.conformance`) builds the
    #: component with in its tiny network, e.g. per-stage values for 4 stages (default:
    #: the config's defaults).
    test_config: ClassVar[dict[str, Any]] = {}

    #: Keys this component adds to :attr:`StageOutput.extras` through :meth:`stage_extras`;
    #: later stages may require them as ``"previous.extras.<key>"``.
    provides: frozenset[str] = frozenset()

    def stage_extras(self, output: StageOutput, ctx: StageContext) -> dict[str, Tensor]:
        """Extra per-stage tensors computed after the depth head (default: none).

        Called for the stage's sampler, aggregator and regularizer, in that order; the
        result is merged into ``output.extras``. Must return exactly :attr:`provides`.
        """
        return {}

    @classmethod
    def component_name(cls) -> str:
        return cls.Config.component_name()
