"""The demo's recipe scales with the budget as docs/compare.md states."""

from __future__ import annotations

import pytest

from mvskit.cli import main
from mvskit.cli.cmd_demo import Recipe


def test_the_base_budget_is_the_default_recipe() -> None:
    assert Recipe.for_budget(15, 100, 10) == Recipe(scenes=10, steps=100, seeds=3)


@pytest.mark.parametrize("minutes", [20, 30, 45, 60, 120])
def test_training_compute_grows_with_the_budget(minutes: float) -> None:
    recipe = Recipe.for_budget(minutes, 100, 10)
    assert recipe.seeds == (3 if minutes < 25 else 5)
    # trained steps over all seeds, relative to the 15-minute recipe's 3 x 100
    assert recipe.seeds * recipe.steps / 300 == pytest.approx(minutes / 15, rel=0.02)
    assert recipe.scenes >= 10


def test_small_budgets_keep_three_seeds() -> None:
    recipe = Recipe.for_budget(1, 100, 10)
    assert recipe.seeds == 3 and recipe.steps == 20


def test_a_bad_budget_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--budget", "0", "--out", "unused"]) == 2
    assert "--budget must be a positive number of minutes" in capsys.readouterr().err
