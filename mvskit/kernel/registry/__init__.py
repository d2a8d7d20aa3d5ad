"""Plugin registry: pluggy hooks, entry-point discovery, component lookup."""

from mvskit.kernel.registry.errors import (
    DuplicateComponentError,
    InvalidComponentError,
    PluginLoadError,
    RegistryError,
    UnknownComponentError,
)
from mvskit.kernel.registry.hookspecs import ENTRY_POINT_GROUP, PROJECT_NAME, hookimpl, hookspec
from mvskit.kernel.registry.manager import Registry, get_registry, reset_registry, use_registry
from mvskit.kernel.registry.register import (
    ComponentEntry,
    ConverterEntry,
    DatasetEntry,
    PluginInfo,
    Register,
)

__all__ = [
    "ENTRY_POINT_GROUP",
    "PROJECT_NAME",
    "ComponentEntry",
    "ConverterEntry",
    "DatasetEntry",
    "DuplicateComponentError",
    "InvalidComponentError",
    "PluginInfo",
    "PluginLoadError",
    "Register",
    "Registry",
    "RegistryError",
    "UnknownComponentError",
    "get_registry",
    "hookimpl",
    "hookspec",
    "reset_registry",
    "use_registry",
]
