"""No conformance check is offered for a kind it does not apply to (the checks' failing
on broken components: test_conformance_detects.py)."""

from __future__ import annotations

import pytest

from mvskit.kernel.slots import SLOTS
from mvskit.testing import conformance


def test_a_check_refuses_a_kind_it_does_not_apply_to() -> None:
    with pytest.raises(conformance.NotApplicable, match="check_hypotheses"):
        conformance.check_hypotheses("mvskit.group_correlation")
    with pytest.raises(conformance.NotApplicable, match="check_gradients"):
        conformance.check_gradients("mvskit.inverse_depth")


def test_cases_hold_only_applicable_checks() -> None:
    cases = conformance.cases()
    kinds = {n: slot.kind for slot in SLOTS for n in conformance.component_names(slot.kind)}
    assert cases and all(conformance.applies(check, kinds[name]) for name, check in cases)
    samplers = {c.__name__ for n, c in cases if n == "mvskit.inverse_depth"}
    assert samplers == {"check_contract", "check_batch_independence", "check_hypotheses"}
    aggregators = {c.__name__ for n, c in cases if n == "mvskit.group_correlation"}
    assert {
        "check_source_permutation",
        "check_responds_to_sources",
        "check_grad_paths",
    } <= aggregators
    assert "check_hypotheses" not in aggregators and "check_features" not in aggregators
    regularizers = {c.__name__ for n, c in cases if n == "mvskit.reg2d"}
    assert "check_translation_equivariance" in regularizers
    assert "check_translation_equivariance" not in aggregators | samplers
