"""Shared test configuration: hypothesis profiles, one torch thread, fresh registries.

Hypothesis profiles (``HYPOTHESIS_PROFILE``):

- ``ci`` (default): derandomised, 40 examples: the same examples on every run, fast;
- ``random``: 40 examples from a fresh seed per run; the seed is printed in the header and
  again after failures (replay with ``HYPOTHESIS_SEED=<seed>``);
- ``nightly``: 1000 examples from a fresh seed, for scheduled runs;
- ``dev``: 25 random examples, for quick local runs.
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path
from typing import Any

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
for _name, _examples in (("random", 40), ("nightly", 1000)):
    settings.register_profile(
        _name,
        derandomize=False,
        deadline=None,
        max_examples=_examples,
        print_blob=True,
        suppress_health_check=[HealthCheck.too_slow],
    )
settings.register_profile("thorough", deadline=None, max_examples=500)
PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "ci")
settings.load_profile(PROFILE)
RANDOMISED = PROFILE in ("random", "nightly", "dev", "thorough")

torch.set_num_threads(1)

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.hookimpl(tryfirst=True)
def pytest_configure(config: pytest.Config) -> None:
    """A randomised profile draws from one seed per run, fresh unless ``HYPOTHESIS_SEED``
    or ``--hypothesis-seed`` gives it (the environment carries it to xdist workers)."""
    if not RANDOMISED or config.getoption("hypothesis_seed", None) is not None:
        return
    seed = os.environ.setdefault("HYPOTHESIS_SEED", str(secrets.randbelow(2**32)))
    config.option.hypothesis_seed = seed


def _seed_line(config: pytest.Config) -> str | None:
    seed = config.getoption("hypothesis_seed", None)
    if seed is None:
        return None
    replay = f"HYPOTHESIS_PROFILE={PROFILE} HYPOTHESIS_SEED={seed}"
    return f"hypothesis profile {PROFILE!r}, seed {seed} (replay: {replay})"


def pytest_report_header(config: pytest.Config) -> str | None:
    return _seed_line(config)


def pytest_terminal_summary(terminalreporter: Any, exitstatus: int, config: pytest.Config) -> None:
    line = _seed_line(config)
    if line is not None and terminalreporter.stats.get("failed"):
        terminalreporter.write_line(line)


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
