"""Registration of the baseline components (entry point ``baselines``)."""

from __future__ import annotations

from importlib import resources

from mvskit.registry import Register, hookimpl


@hookimpl
def mvskit_register(register: Register) -> None:
    register.presets(resources.files("mvskit_baselines") / "presets")
