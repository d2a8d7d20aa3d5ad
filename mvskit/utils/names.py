"""Hints for misspelt names."""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Sequence


def did_you_mean(unknown: Iterable[str], known: Sequence[str]) -> str:
    """``'a' (did you mean 'b'?), 'c'``: each unknown name, quoted, with its closest known
    name where there is one."""
    hints = []
    for name in unknown:
        close = difflib.get_close_matches(name, known, n=1)
        hints.append(f"{name!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
    return ", ".join(hints)
