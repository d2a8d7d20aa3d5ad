"""Measuring mvskit's network and a reference structure with the same weights, each in a
fresh process, and printing the two side by side (ratios mvskit / reference-structure)."""

from __future__ import annotations

import argparse
from pathlib import Path

from mvskit.profiling.forward import BenchResult, format_results, run_isolated

#: the repository root, where the ``benchmarks`` package of reference structures lives
REPO = Path(__file__).resolve().parents[1]


def run_pair(
    module: str,
    config: str,
    size: tuple[int, int],
    views: int,
    threads: int,
    repeats: int,
    precisions: tuple[str, ...] = ("fp32",),
) -> list[BenchResult]:
    """Benchmarks ``module:build_reference`` (float32) then ``module:build_mvskit``
    (``config``) at each of ``precisions`` and prints their table, with ratios to the
    reference structure; returns the results in that order."""
    rows = [("reference-structure", "build_reference", "fp32")]
    rows += [("mvskit", "build_mvskit", p) for p in precisions]
    results = [
        run_isolated(
            {
                "label": label,
                "threads": threads,
                "size": size,
                "views": views,
                "batch": 1,
                "warmup": 1,
                "repeats": repeats,
                "builder": f"{module}:{builder}",
                "builder_args": {"config": config},
                "pythonpath": [str(REPO)],
                "precision": precision,
            }
        )
        for label, builder, precision in rows
    ]
    h, w = size
    print(f"\n{config} forward, {h}x{w}, V={views}, {threads} thread(s)")
    print(format_results(results, baseline=0), flush=True)
    return results


def add_precision_argument(parser: argparse.ArgumentParser) -> None:
    """``--precision fp32 [bf16 ...]``: the mvskit rows :func:`run_pair` measures."""
    parser.add_argument(
        "--precision",
        nargs="+",
        choices=("fp32", "bf16", "fp16"),
        default=["fp32"],
        help="mvskit rows to measure (the reference structure runs in float32)",
    )
