"""Measuring mvskit's network and a reference structure with the same weights, each in a
fresh process, and printing the two side by side (ratios mvskit / reference-structure);
what the side-by-side benchmarks (``bench_icg_forward.py``, ``bench_baselines_forward.py``)
share: their options, the loop over configs and thread counts, and the per-stage
agreement their ``--check`` prints."""

from __future__ import annotations

import argparse
import statistics
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import torch

from mvskit.cli.common import add_forward_timing, add_switch
from mvskit.profiling.flops import nominal_peak
from mvskit.profiling.forward import BenchResult, cpu_description, format_results, run_isolated
from mvskit.utils import hugepages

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
    rounds: int = 1,
    flops: bool = False,
) -> list[BenchResult]:
    """Benchmarks ``module:build_reference`` (float32) then ``module:build_mvskit``
    (``config``) at each of ``precisions`` and prints their table, with ratios to the
    reference structure; returns the results in that order (of the last round).

    The reference structure runs twice: with torch's default allocations, as the official
    scripts run, and with huge-page allocations (:mod:`mvskit.utils.hugepages`), as
    mvskit's rows and command line run. The table's ratios are to the first; the lines
    after it give mvskit's ratios to the second too, the difference the code structure
    makes alone. With ``rounds`` > 1 every row is measured once per round, the rows of a
    round one after the other, and the ratios are printed per round with their median:
    on a shared machine the load moves between processes, and the spread over rounds is
    how far one ratio can be trusted.
    """
    rows = [
        ("reference-structure", "build_reference", "fp32", False),
        ("reference-structure", "build_reference", "fp32", True),
    ]
    rows += [("mvskit", "build_mvskit", p, True) for p in precisions]
    h, w = size
    print(f"\n{config} forward, {h}x{w}, V={views}, {threads} thread(s); {cpu_description()}")
    peak = nominal_peak() if flops else None
    if peak is not None:
        print(f"{peak.describe()}; convolutions and matrix products counted")
    per_round: list[list[BenchResult]] = []
    for index in range(rounds):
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
                    "env": hugepages.environment(huge),
                    "flops": flops,
                }
            )
            for label, builder, precision, huge in rows
        ]
        per_round.append(results)
        if rounds > 1:
            print(f"round {index + 1} of {rounds}")
        print(format_results(results, baseline=0, peak=peak), flush=True)
    for k in range(2, len(rows)):
        for base, what in ((0, "default allocations"), (1, "huge pages")):
            time_ratios = [r[k].median_s / r[base].median_s for r in per_round]
            peak_ratios = [r[k].peak_rss_mib / r[base].peak_rss_mib for r in per_round]
            print(
                f"{rows[k][0]} {rows[k][2]} against the reference structure with {what}: "
                f"time {_ratios(time_ratios)}, peak {_ratios(peak_ratios)}"
            )
    return per_round[-1]


def _ratios(values: list[float]) -> str:
    """``0.42x`` for one value; ``median 0.42x (0.38-0.47 over 3 rounds)`` for several."""
    if len(values) == 1:
        return f"{values[0]:.2f}x"
    return (
        f"median {statistics.median(values):.2f}x ({min(values):.2f}-{max(values):.2f} "
        f"over {len(values)} rounds)"
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--size``, ``--views``, ``--threads`` (default 1 2), ``--repeats``, ``--precision``
    (the mvskit rows :func:`run_pair` measures), ``--rounds`` and ``--check``."""
    add_forward_timing(
        parser,
        threads=[1, 2],
        precision_help="mvskit rows to measure (the reference structure runs in float32)",
    )
    parser.add_argument(
        "--rounds",
        type=int,
        default=1,
        help="measure every row this many times, in alternation, and print the ratios of "
        "each round with their median (default 1)",
    )
    add_switch(parser, "--check", "first check on a small input that both agree")
    add_switch(
        parser,
        "--flops",
        "also count each row's floating-point operations per forward and print the rate "
        "and its share of the CPU's nominal peak",
    )


def run_pairs(module: str, configs: Iterable[str], args: argparse.Namespace) -> None:
    """:func:`run_pair` for each of ``configs`` at each of ``args.threads``, with the
    options of :func:`add_arguments`."""
    for config in configs:
        for threads in args.threads:
            run_pair(
                module,
                config,
                args.size,
                args.views,
                threads,
                args.repeats,
                tuple(args.precision),
                rounds=args.rounds,
                flops=args.flops,
            )


def stage_agreement(ours: Any, ref: Any, batch: Any) -> list[tuple[float, float]]:
    """Loads ``ours``' weights into the reference structure ``ref``, runs both on
    ``batch`` and returns per stage the fraction of pixels where both choose the same
    depth and the largest probability difference."""
    ref.net.load_state_dict(ours.state_dict())
    with torch.inference_mode():
        a, b = ours(batch), ref(batch)
    return [
        ((x.depth == y.depth).float().mean().item(), (x.prob - y.prob).abs().max().item())
        for x, y in zip(a.stages, b, strict=True)
    ]
