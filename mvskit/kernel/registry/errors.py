"""Errors raised by plugin loading and name resolution."""

from __future__ import annotations

__all__ = [
    "DuplicateComponentError",
    "InvalidComponentError",
    "PluginLoadError",
    "RegistryError",
    "UnknownComponentError",
]


class RegistryError(Exception):
    """Base class of registry errors."""


class PluginLoadError(RegistryError):
    """A plugin failed to import or to register (raised in strict mode)."""


class DuplicateComponentError(RegistryError):
    """Two plugins registered the same component name."""


class UnknownComponentError(RegistryError, KeyError):
    """A config named a component that no loaded plugin provides."""

    def __str__(self) -> str:  # KeyError would repr() the message
        return str(self.args[0]) if self.args else ""


class InvalidComponentError(RegistryError, TypeError):
    """A registered class does not follow the component contract."""
