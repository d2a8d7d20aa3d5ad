"""The end-to-end table the fusion and evaluation benchmarks print: per implementation, the
median wall and CPU seconds of its alternating runs and their ratio to the reference's."""

from __future__ import annotations

import statistics
from collections.abc import Sequence

#: implementation -> its runs' (wall seconds, CPU seconds)
Times = dict[str, list[tuple[float, float]]]


def medians(times: Times, per: int = 1) -> tuple[dict[str, float], dict[str, float]]:
    """The median wall and the median CPU seconds of each implementation, divided by
    ``per`` (e.g. the number of reference views a run fused)."""
    wall = {k: statistics.median(w for w, _ in v) / per for k, v in times.items()}
    cpu = {k: statistics.median(c for _, c in v) / per for k, v in times.items()}
    return wall, cpu


def print_ratio_table(
    wall: dict[str, float],
    cpu: dict[str, float],
    rows: Sequence[tuple[str, str]],
    *,
    title: str,
    width: int,
    digits: int,
    reference: str = "ref",
) -> None:
    """``title``, then one line per ``(key, label)`` of ``rows``: wall and CPU seconds with
    ``digits`` decimals, each with the reference's time divided by it (the speed-up); a
    blank line before and after."""
    print()
    print(title)
    print(f"{'implementation':{width}s} {'wall s':>7s} {'ratio':>6s} {'CPU s':>7s} {'ratio':>6s}")
    for key, label in rows:
        print(
            f"{label:{width}s} {wall[key]:7.{digits}f} {wall[reference] / wall[key]:5.1f}x "
            f"{cpu[key]:7.{digits}f} {cpu[reference] / cpu[key]:5.1f}x"
        )
    print()
