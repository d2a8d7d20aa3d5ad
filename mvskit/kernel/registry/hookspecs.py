"""The hooks a plugin implements.

A plugin is a module (or object) exposed under the ``mvskit`` entry-point group. It
implements :func:`mvskit_register` with the :data:`hookimpl` marker::

    from mvskit.kernel.registry import hookimpl

    @hookimpl
    def mvskit_register(register):
        register.component(MyAggregator)
        register.presets(importlib.resources.files(__package__) / "presets")
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import pluggy

if TYPE_CHECKING:
    from mvskit.kernel.registry.register import Register

PROJECT_NAME = "mvskit"
ENTRY_POINT_GROUP = "mvskit"

hookspec = pluggy.HookspecMarker(PROJECT_NAME)
hookimpl = pluggy.HookimplMarker(PROJECT_NAME)


@hookspec
def mvskit_register(register: Register) -> None:
    """Registers the plugin's components, presets and checkpoint converters.

    ``register`` is bound to the calling plugin, so everything registered through it is
    attributed to the plugin's distribution. Called once per plugin, in load order.
    """
