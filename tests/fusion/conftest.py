"""Small synthetic scenes for the fusion tests."""

from __future__ import annotations

import pytest

from mvskit.fusion.synthetic import SyntheticScene, synthetic_scene


@pytest.fixture(scope="session")
def scene() -> SyntheticScene:
    """6 views of 40x56 with 5 sources each."""
    return synthetic_scene(6, 40, 56, seed=3)
