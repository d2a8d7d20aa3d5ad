"""Every registered stage component passes every conformance check that applies to it."""

from __future__ import annotations

import pytest

from mvskit.testing import conformance

NAMES = conformance.component_names()
CASES = conformance.cases()


def test_every_kind_is_covered() -> None:
    kinds = {n.split(".")[0] for n in NAMES}
    assert {"mvskit", "icg"} <= kinds
    assert len(NAMES) >= 7
    # every component gets at least its kind's behaviour checks, never only shape checks
    assert {name for name, _ in CASES} == set(NAMES)


@pytest.mark.parametrize(("name", "check"), CASES, ids=conformance.case_id)
def test_conformance(name: str, check) -> None:
    check(name)
