"""Every registered stage component passes every conformance check."""

from __future__ import annotations

import pytest

from mvskit.testing import conformance

NAMES = conformance.component_names()


def test_every_kind_is_covered() -> None:
    kinds = {n.split(".")[0] for n in NAMES}
    assert {"mvskit", "icg"} <= kinds
    assert len(NAMES) >= 7


@pytest.mark.parametrize("check", conformance.STAGE_CHECKS, ids=lambda c: c.__name__)
@pytest.mark.parametrize("name", NAMES)
def test_conformance(name: str, check) -> None:
    check(name)
