"""Plugin registry: pluggy hooks, entry-point discovery, component lookup."""

from mvskit.kernel.registry import errors, register
from mvskit.kernel.registry.errors import *  # noqa: F403 (the names of errors.__all__)
from mvskit.kernel.registry.hookspecs import ENTRY_POINT_GROUP, PROJECT_NAME, hookimpl, hookspec
from mvskit.kernel.registry.manager import Registry, get_registry, reset_registry, use_registry
from mvskit.kernel.registry.register import *  # noqa: F403 (the names of register.__all__)

__all__ = [
    *errors.__all__,
    *register.__all__,
    "ENTRY_POINT_GROUP",
    "PROJECT_NAME",
    "Registry",
    "get_registry",
    "hookimpl",
    "hookspec",
    "reset_registry",
    "use_registry",
]
