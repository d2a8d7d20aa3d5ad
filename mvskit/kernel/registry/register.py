"""The object a plugin's ``mvskit_register`` hook receives."""

from __future__ import annotations

import inspect
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib.abc import Traversable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mvskit.kernel.interfaces.component import Component, ComponentKind
from mvskit.kernel.registry.errors import DuplicateComponentError, InvalidComponentError

if TYPE_CHECKING:
    from mvskit.kernel.registry.manager import Registry

__all__ = ["ComponentEntry", "ConverterEntry", "DatasetEntry", "PluginInfo", "Register"]

NAME_PATTERN = re.compile(r"^[a-z][a-z0-9_]*\.[a-z][a-z0-9_]*$")


@dataclass
class PluginInfo:
    """A loaded (or failed) plugin: its entry point and distribution."""

    name: str
    value: str
    distribution: str
    version: str
    error: str | None = None
    cause: BaseException | None = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        return self.error is None

    def describe(self) -> str:
        return f"{self.name} ({self.distribution} {self.version})"


@dataclass
class ComponentEntry:
    """A registered component."""

    name: str
    kind: ComponentKind
    cls: type[Component]
    plugin: PluginInfo

    @property
    def config_class(self) -> Any:
        return self.cls.Config

    def schema(self) -> dict[str, Any]:
        return dict(self.cls.Config.model_json_schema())

    @property
    def summary(self) -> str:
        doc = (self.cls.__doc__ or "").strip().splitlines()
        return doc[0] if doc else ""


@dataclass
class ConverterEntry:
    """A checkpoint converter: ``fn(checkpoint_dict) -> (config_dict, state_dict)``."""

    name: str
    fn: Callable[[dict[str, Any]], Any]  # -> mvskit.network.checkpoint.ConvertedCheckpoint
    description: str
    plugin: PluginInfo


@dataclass
class DatasetEntry:
    """A registered dataset adapter: ``cls(root, **options)`` reads one layout."""

    kind: str
    cls: type[Any]
    plugin: PluginInfo

    def options(self) -> list[str]:
        """The keyword-only constructor options, along the class hierarchy."""
        names: list[str] = []
        for klass in self.cls.__mro__:
            if klass is object or "__init__" not in vars(klass):
                continue
            for name, p in inspect.signature(vars(klass)["__init__"]).parameters.items():
                if p.kind is p.KEYWORD_ONLY and name not in names:
                    names.append(name)
        return names


class Register:
    """Collects what one plugin registers; bound to that plugin for attribution."""

    def __init__(self, registry: Registry, plugin: PluginInfo) -> None:
        self._registry = registry
        self.plugin = plugin

    def component(self, cls: type[Component]) -> type[Component]:
        """Registers a component class (usable as a decorator)."""
        kind = getattr(cls, "kind", None)
        if not isinstance(kind, ComponentKind):
            raise InvalidComponentError(
                f"{cls.__qualname__} does not implement one of the mvskit interfaces "
                f"(FeatureExtractor, DepthSampler, CostAggregator, Regularizer, Fuser, Loss)"
            )
        abstract: frozenset[str] = getattr(cls, "__abstractmethods__", frozenset())
        if abstract:
            missing = ", ".join(sorted(abstract))
            raise InvalidComponentError(
                f"{cls.__qualname__} leaves abstract methods unimplemented: {missing}"
            )
        try:
            name = cls.component_name()
        except (AttributeError, TypeError) as exc:
            raise InvalidComponentError(f"{cls.__qualname__}: {exc}") from exc
        if not NAME_PATTERN.match(name):
            raise InvalidComponentError(
                f"component name {name!r} of {cls.__qualname__} must be namespaced as "
                f"'<namespace>.<name>' in lower case, e.g. 'icg.cva'"
            )
        existing = self._registry._components.get(name)
        if existing is not None:
            raise self._twice(
                f"component {name!r}",
                existing.plugin,
                f" (plugin {existing.plugin.name!r}, "
                f"{existing.cls.__module__}.{existing.cls.__qualname__})",
                f" (plugin {self.plugin.name!r}, {cls.__module__}.{cls.__qualname__})",
            )
        self._registry._components[name] = ComponentEntry(name, kind, cls, self.plugin)
        return cls

    def presets(self, directory: Traversable | Path) -> None:
        """Registers the ``<name>.yaml`` (or ``.yml``) preset configs of a directory (none
        if it does not exist)."""
        self._yaml_directory("preset", self._registry._presets, directory)

    def comparisons(self, directory: Traversable | Path, *, demo: str | None = None) -> None:
        """Registers the ``<name>.yaml`` comparison specs of a directory (``mvskit compare
        NAME``); ``demo`` names the one ``mvskit demo`` runs (at most one per registry)."""
        self._yaml_directory("comparison", self._registry._comparisons, directory)
        if demo is None:
            return
        if demo not in self._registry._comparisons:
            raise InvalidComponentError(f"demo {demo!r} is not a comparison in {directory}")
        if self._registry._demo is not None:
            name, owner = self._registry._demo
            raise DuplicateComponentError(
                f"the demo is registered twice: {name!r} by {owner.distribution} "
                f"{owner.version} and {demo!r} by {self.plugin.distribution} "
                f"{self.plugin.version}"
            )
        self._registry._demo = (demo, self.plugin)

    def dataset(self, cls: type[Any]) -> type[Any]:
        """Registers a dataset adapter class under its ``kind`` attribute (``data.kind``)."""
        kind = getattr(cls, "kind", None)
        if not isinstance(kind, str) or not kind:
            raise InvalidComponentError(f"dataset {cls.__qualname__} has no 'kind' name")
        existing = self._registry._datasets.get(kind)
        if existing is not None:
            raise self._twice(f"dataset kind {kind!r}", existing.plugin)
        self._registry._datasets[kind] = DatasetEntry(kind, cls, self.plugin)
        return cls

    def _twice(
        self, what: str, owner: PluginInfo, before: str = "", now: str = ""
    ) -> DuplicateComponentError:
        """``<what> is registered twice: by <owner><before> and by <this plugin><now>``."""
        return DuplicateComponentError(
            f"{what} is registered twice: by {owner.distribution} {owner.version}{before} "
            f"and by {self.plugin.distribution} {self.plugin.version}{now}"
        )

    def _yaml_directory(
        self,
        what: str,
        known: dict[str, tuple[Traversable | Path, PluginInfo]],
        directory: Traversable | Path,
    ) -> None:
        if not directory.is_dir():
            return
        for item in sorted(directory.iterdir(), key=lambda p: p.name):
            if not item.name.endswith((".yaml", ".yml")):
                continue
            name = item.name.rsplit(".", 1)[0]
            if name in known:
                path, owner = known[name]
                raise self._twice(f"{what} {name!r}", owner, f" ({path})", f" ({item})")
            known[name] = (item, self.plugin)

    def converter(
        self, name: str, fn: Callable[[dict[str, Any]], Any], description: str = ""
    ) -> None:
        """Registers a checkpoint converter selected by ``mvskit convert --from NAME``."""
        existing = self._registry._converters.get(name)
        if existing is not None:
            raise DuplicateComponentError(
                f"converter {name!r} is registered twice: by {existing.plugin.distribution} "
                f"and by {self.plugin.distribution}"
            )
        self._registry._converters[name] = ConverterEntry(name, fn, description, self.plugin)
