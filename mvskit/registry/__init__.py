"""Plugin registry: pluggy hooks, entry-point discovery, component lookup."""

from mvskit.registry.errors import (
    DuplicateComponentError,
    InvalidComponentError,
    PluginLoadError,
    RegistryError,
    UnknownComponentError,
)
from mvskit.registry.hookspecs import ENTRY_POINT_GROUP, PROJECT_NAME, hookimpl, hookspec
from mvskit.registry.manager import Registry, get_registry, reset_registry, use_registry
from mvskit.registry.register import ComponentEntry, ConverterEntry, PluginInfo, Register

__all__ = [
    "ENTRY_POINT_GROUP",
    "PROJECT_NAME",
    "ComponentEntry",
    "ConverterEntry",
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
