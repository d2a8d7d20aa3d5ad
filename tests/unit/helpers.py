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


def small_icg(hypotheses: str = "[4,4,4,4]") -> list[str]:
    """Overrides that make ``icg_mvsnet`` small enough for unit tests (narrow pyramid and
    regularizers, few hypotheses per stage)."""
    return [
        "model.feature.base_channels=4",
        "model.regularizer.base_channels=4",
        f"model.sampler.num_hypotheses={hypotheses}",
    ]
