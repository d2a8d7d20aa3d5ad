"""The base of every component that is a torch module."""

from __future__ import annotations

from typing import Generic, TypeVar

from torch import nn

from mvskit.kernel.interfaces.component import Component
from mvskit.kernel.settings import ComponentConfig

SpecT = TypeVar("SpecT")


class ComponentModule(nn.Module, Component, Generic[SpecT]):
    """A component built as ``Class(config, spec)``: a torch module holding both.

    ``spec`` is what assembly tells the component about its place in the network: a typed
    per-slot spec (:class:`~mvskit.kernel.records.AggregatorSpec`, ...) for the per-stage
    slots, the number of stages for the extractor and the loss (which those interfaces
    expose as ``num_stages``).
    """

    def __init__(self, config: ComponentConfig, spec: SpecT) -> None:
        super().__init__()
        self.config = config
        self.spec = spec


class StagesModule(ComponentModule[int]):
    """A component that knows only how many stages the network has."""

    @property
    def num_stages(self) -> int:
        return self.spec
