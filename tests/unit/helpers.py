"""Registries for tests that add their own components."""

from __future__ import annotations

from mvskit.kernel.registry import Register, Registry, hookimpl


def registry_with(plugin: str, *components: type) -> Registry:
    """A fresh strict registry of the installed plugins plus ``components``, registered in
    this order by a plugin named ``plugin``."""
    reg = Registry.from_entry_points(strict=True, disable="")

    class Plugin:
        @hookimpl
        def mvskit_register(self, register: Register) -> None:
            for cls in components:
                register.component(cls)

    reg.add_plugin(Plugin(), plugin)
    return reg
