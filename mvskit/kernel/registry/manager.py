"""Plugin discovery and component lookup.

Plugins are found through the ``mvskit`` entry-point group and loaded one at a time: a
plugin that fails to import or to register is recorded (entry point, distribution,
version, cause) and skipped, and the others still load. Environment variables:

- ``MVSKIT_PLUGINS_STRICT=1``: a failing plugin raises :class:`PluginLoadError` instead.
- ``MVSKIT_DISABLE_PLUGINS=1`` (or ``all``): load only core's built-in components;
  ``MVSKIT_DISABLE_PLUGINS=icg,baselines``: skip those entry points (or distributions).

Duplicate component (and preset) names are always an error, naming both distributions.
"""

from __future__ import annotations

import contextlib
import contextvars
import difflib
import os
import threading
import warnings
from collections.abc import Iterator
from importlib import metadata
from importlib.abc import Traversable
from pathlib import Path
from typing import Any

import pluggy

from mvskit.kernel.interfaces.component import ComponentKind
from mvskit.kernel.registry import hookspecs
from mvskit.kernel.registry.errors import (
    DuplicateComponentError,
    PluginLoadError,
    RegistryError,
    UnknownComponentError,
)
from mvskit.kernel.registry.register import (
    ComponentEntry,
    ConverterEntry,
    DatasetEntry,
    PluginInfo,
    Register,
)

CORE_DISTRIBUTION = "mvskit"
STRICT_ENV = "MVSKIT_PLUGINS_STRICT"
DISABLE_ENV = "MVSKIT_DISABLE_PLUGINS"


def _truthy(value: str | None) -> bool:
    return (value or "").strip().lower() in {"1", "true", "yes", "on"}


class Registry:
    """The components, presets and converters of a set of plugins."""

    def __init__(self, *, strict: bool = False) -> None:
        self.strict = strict
        self.pm = pluggy.PluginManager(hookspecs.PROJECT_NAME)
        self.pm.add_hookspecs(hookspecs)
        self.plugins: list[PluginInfo] = []
        self.disabled: list[PluginInfo] = []
        self._components: dict[str, ComponentEntry] = {}
        self._presets: dict[str, tuple[Traversable | Path, PluginInfo]] = {}
        self._converters: dict[str, ConverterEntry] = {}
        self._comparisons: dict[str, tuple[Traversable | Path, PluginInfo]] = {}
        self._datasets: dict[str, DatasetEntry] = {}
        self._demo: tuple[str, PluginInfo] | None = None

    # ------------------------------------------------------------------ loading
    @classmethod
    def from_entry_points(
        cls, *, strict: bool | None = None, disable: str | None = None
    ) -> Registry:
        """Loads every installed plugin (honouring the environment variables)."""
        strict = _truthy(os.environ.get(STRICT_ENV)) if strict is None else strict
        disable = os.environ.get(DISABLE_ENV, "") if disable is None else disable
        registry = cls(strict=strict)
        disabled_names = {d.strip() for d in disable.split(",") if d.strip()}
        disable_all = bool(disabled_names & {"1", "all", "true", "yes"})
        eps = sorted(
            metadata.entry_points(group=hookspecs.ENTRY_POINT_GROUP),
            key=lambda ep: (_dist_name(ep) != CORE_DISTRIBUTION, ep.name),
        )
        if not disable_all:
            known = {ep.name for ep in eps} | {_dist_name(ep) for ep in eps}
            unknown = sorted(disabled_names - known)
            if unknown:
                warnings.warn(
                    f"{DISABLE_ENV} names no installed plugin: {', '.join(unknown)} "
                    f"(entry points: {', '.join(sorted(ep.name for ep in eps))})",
                    RuntimeWarning,
                    stacklevel=2,
                )
        for ep in eps:
            dist, version = _dist_name(ep), _dist_version(ep)
            info = PluginInfo(name=ep.name, value=ep.value, distribution=dist, version=version)
            external = dist != CORE_DISTRIBUTION
            if external and (disable_all or ep.name in disabled_names or dist in disabled_names):
                registry.disabled.append(info)
                continue
            try:
                obj = ep.load()
            except Exception as exc:
                registry._fail(info, f"import of {ep.value!r} failed", exc)
                continue
            registry._register(obj, info)
        return registry

    def add_plugin(
        self, obj: Any, name: str, *, distribution: str = "<in-process>", version: str = "0"
    ) -> PluginInfo:
        """Registers an already-imported plugin object (a module or any object with an
        ``mvskit_register`` hook implementation)."""
        info = PluginInfo(name=name, value=repr(obj), distribution=distribution, version=version)
        self._register(obj, info)
        return info

    def _register(self, obj: Any, info: PluginInfo) -> None:
        before = {
            "components": set(self._components),
            "presets": set(self._presets),
            "converters": set(self._converters),
            "comparisons": set(self._comparisons),
            "datasets": set(self._datasets),
        }
        demo_before = self._demo
        try:
            self.pm.register(obj, name=info.name)
            self.pm.check_pending()
            impls = [
                impl for impl in self.pm.hook.mvskit_register.get_hookimpls() if impl.plugin is obj
            ]
            if not impls:
                raise RegistryError("the plugin implements no mvskit_register hook")
            register = Register(self, info)
            for impl in impls:
                impl.function(register=register)
        except Exception as exc:
            # roll back whatever the plugin registered before it failed
            for what, keys in before.items():
                table = getattr(self, f"_{what}")
                for key in set(table) - keys:
                    del table[key]
            self._demo = demo_before
            with contextlib.suppress(Exception):
                self.pm.unregister(obj)
            if self.strict and isinstance(exc, DuplicateComponentError):
                raise
            # a name another plugin already holds refuses this plugin alone: it is reported
            # as failed (both distributions named) and every other plugin still loads
            self._fail(info, "registration failed", exc)
            return
        self.plugins.append(info)

    def _fail(self, info: PluginInfo, what: str, exc: BaseException) -> None:
        info.error = f"{what}: {type(exc).__name__}: {exc}"
        info.cause = exc
        self.plugins.append(info)
        message = (
            f"mvskit plugin {info.name!r} (entry point {info.value!r}, distribution "
            f"{info.distribution} {info.version}) was not loaded: {info.error}"
        )
        if self.strict:
            raise PluginLoadError(message) from exc
        warnings.warn(message, RuntimeWarning, stacklevel=3)

    # ------------------------------------------------------------------ lookup
    @property
    def loaded_plugins(self) -> list[PluginInfo]:
        return [p for p in self.plugins if p.ok]

    @property
    def failed_plugins(self) -> list[PluginInfo]:
        return [p for p in self.plugins if not p.ok]

    def components(self, kind: ComponentKind | str | None = None) -> list[ComponentEntry]:
        kind = ComponentKind(kind) if kind is not None else None
        return sorted(
            (e for e in self._components.values() if kind is None or e.kind == kind),
            key=lambda e: (e.kind.value, e.name),
        )

    def get(self, kind: ComponentKind | str, name: str) -> ComponentEntry:
        kind = ComponentKind(kind)
        entry = self._components.get(name)
        if entry is not None and entry.kind == kind:
            return entry
        same_kind = [e.name for e in self.components(kind)]
        if entry is not None:
            problem = f"{name!r} is a {entry.kind.value}, not a {kind.value}"
        else:
            problem = f"unknown {kind.value} {name!r}"
        raise UnknownComponentError(self._explain(problem, name, same_kind))

    def presets(self) -> dict[str, tuple[Traversable | Path, PluginInfo]]:
        """Preset name -> (file, plugin that registered it)."""
        return dict(self._presets)

    def preset(self, name: str) -> Traversable | Path:
        presets = self.presets()
        if name not in presets:
            raise UnknownComponentError(
                self._explain(f"unknown preset {name!r}", name, sorted(presets))
            )
        return presets[name][0]

    def comparisons(self) -> dict[str, tuple[Traversable | Path, PluginInfo]]:
        """Built-in comparison spec name -> (file, plugin that registered it)."""
        return dict(self._comparisons)

    def comparison(self, name: str) -> Traversable | Path:
        if name not in self._comparisons:
            raise UnknownComponentError(
                self._explain(f"unknown comparison {name!r}", name, sorted(self._comparisons))
            )
        return self._comparisons[name][0]

    def demo(self) -> str:
        """The comparison ``mvskit demo`` runs (registered by a plugin)."""
        if self._demo is None:
            raise UnknownComponentError(
                self._explain("no plugin registers a demo comparison", "", [])
            )
        return self._demo[0]

    def datasets(self) -> dict[str, DatasetEntry]:
        """Dataset kind -> entry, in registration order."""
        return dict(self._datasets)

    def dataset(self, kind: str) -> DatasetEntry:
        if kind not in self._datasets:
            raise UnknownComponentError(
                self._explain(f"unknown dataset kind {kind!r}", kind, list(self._datasets))
            )
        return self._datasets[kind]

    def converters(self) -> list[ConverterEntry]:
        return sorted(self._converters.values(), key=lambda c: c.name)

    def converter(self, name: str) -> ConverterEntry:
        if name not in self._converters:
            raise UnknownComponentError(
                self._explain(f"unknown checkpoint format {name!r}", name, sorted(self._converters))
            )
        return self._converters[name]

    def _explain(self, problem: str, name: str, candidates: list[str]) -> str:
        close = difflib.get_close_matches(name, candidates, n=3, cutoff=0.5)
        parts = [problem + "."]
        if close:
            parts.append(f"Did you mean: {', '.join(close)}?")
        parts.append(f"Available: {', '.join(candidates) if candidates else '(none)'}.")
        loaded = ", ".join(p.describe() for p in self.loaded_plugins) or "(none)"
        parts.append(f"Loaded plugins: {loaded}.")
        if self.failed_plugins:
            parts.append(
                "Failed plugins: "
                + "; ".join(f"{p.describe()}: {p.error}" for p in self.failed_plugins)
                + "."
            )
        if self.disabled:
            parts.append(
                "Disabled plugins: " + ", ".join(p.describe() for p in self.disabled) + "."
            )
        return " ".join(parts)


def _dist_name(ep: metadata.EntryPoint) -> str:
    dist = getattr(ep, "dist", None)
    return dist.metadata["Name"] if dist is not None else "<unknown>"


def _dist_version(ep: metadata.EntryPoint) -> str:
    dist = getattr(ep, "dist", None)
    return dist.version if dist is not None else "?"


_current: contextvars.ContextVar[Registry | None] = contextvars.ContextVar(
    "mvskit_registry", default=None
)
_default: Registry | None = None
_lock = threading.Lock()


def get_registry() -> Registry:
    """The registry in effect: the one set by :func:`use_registry`, else the installed
    plugins (loaded once per process)."""
    current = _current.get()
    if current is not None:
        return current
    global _default
    with _lock:
        if _default is None:
            _default = Registry.from_entry_points()
        return _default


def reset_registry() -> None:
    """Forgets the process-wide registry so the next lookup reloads the plugins."""
    global _default
    with _lock:
        _default = None


@contextlib.contextmanager
def use_registry(registry: Registry) -> Iterator[Registry]:
    """Makes ``registry`` the one :func:`get_registry` returns inside the block."""
    token = _current.set(registry)
    try:
        yield registry
    finally:
        _current.reset(token)
