"""Every command's --help reads as text (no literal printf escapes), and the shared
arguments mean what it says."""

from __future__ import annotations

import argparse

import pytest

from mvskit.cli import build_parser
from mvskit.cli.common import CLIError, dataset_options


def _parsers() -> list[tuple[str, argparse.ArgumentParser]]:
    found = []

    def walk(name: str, parser: argparse.ArgumentParser) -> None:
        found.append((name, parser))
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub, child in action.choices.items():
                    walk(f"{name} {sub}".strip(), child)

    walk("mvskit", build_parser())
    return found


@pytest.mark.parametrize(("name", "parser"), _parsers(), ids=lambda x: getattr(x, "prog", x))
def test_help_has_no_literal_escapes(name: str, parser: argparse.ArgumentParser) -> None:
    text = parser.format_help()
    assert "%%" not in text, f"`{name} --help` shows a literal %%:\n{text}"
    if name != "mvskit":
        assert parser.description, f"`{name} --help` has no description"


@pytest.mark.parametrize("command", ["infer", "reconstruct"])
def test_num_views_0_means_every_listed_source(command: str) -> None:
    parser = build_parser()
    base = [command, "model.ckpt", "--data", "d", "--out", "o"]
    assert dataset_options(parser.parse_args([*base, "--num-views", "0"]))["num_views"] is None
    assert dataset_options(parser.parse_args([*base, "--num-views", "3"]))["num_views"] == 3
    with pytest.raises(CLIError, match="--num-views 1: expected 2 or more .* or 0 for every"):
        dataset_options(parser.parse_args([*base, "--num-views", "1"]))
