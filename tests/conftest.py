"""Shared test configuration: hypothesis profiles, one torch thread, fresh registries."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch
from hypothesis import HealthCheck, settings

from mvskit.kernel.registry import Registry, use_registry

settings.register_profile(
    "ci",
    derandomize=True,
    deadline=None,
    max_examples=40,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("dev", deadline=None, max_examples=25)
settings.register_profile("thorough", deadline=None, max_examples=500)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

torch.set_num_threads(1)

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def registry() -> Registry:
    """A registry freshly loaded from the installed entry points (strict), in effect for the
    test."""
    reg = Registry.from_entry_points(strict=True, disable="")
    with use_registry(reg):
        yield reg


@pytest.fixture(autouse=True)
def _fresh_default_registry(registry: Registry) -> None:
    """Every test runs with its own registry."""
