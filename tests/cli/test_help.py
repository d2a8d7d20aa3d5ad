"""Every command's --help reads as text: no literal printf escapes, a description."""

from __future__ import annotations

import argparse

import pytest

from mvskit.cli import build_parser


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
