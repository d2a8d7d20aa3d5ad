"""``mvskit compare SPEC --data DIR --out OUT`` and ``mvskit compare --report-only OUT``."""

from __future__ import annotations

import argparse
from pathlib import Path

from mvskit.cli.common import CLIError, add_switch, command, output_folder

HELP = (
    "train, test, fuse, score and profile the variants "
    "of a comparison spec, and report the differences with intervals and verdicts"
)


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "spec",
        nargs="?",
        help="comparison spec: a YAML file, or the name of a comparison a plugin registers "
        "(an unknown name lists them; a file of that name wins)",
    )
    p.add_argument(
        "--data",
        help="a `mvskit synth` folder (train on its lists/train.txt scans, test on lists/val.txt)",
    )
    p.add_argument(
        "--out", type=output_folder("--out"), help="output folder (re-running continues it)"
    )
    p.add_argument("--views", type=int, help="views per sample (default: the dataset's)")
    p.add_argument("--seeds", type=int, nargs="+", help="replace the spec's seeds")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override applied to every variant (e.g. train.max_steps=100)",
    )
    p.add_argument(
        "--jobs",
        type=int,
        default=1,
        metavar="N",
        help="training runs (variants x seeds) at once, in separate processes; torch "
        "threads are split between them (default 1)",
    )
    p.add_argument(
        "--report-only",
        metavar="DIR",
        help="rewrite DIR's report.md, results.csv and plots from DIR/results.json, "
        "training nothing",
    )
    add_switch(p, "--quiet", "no progress bars")


def compare(args: argparse.Namespace) -> int:
    # lazy: a command imports its job's packages only when it runs (fast --help)
    from mvskit.compare import (
        ComparisonData,
        ComparisonSpec,
        rewrite_report,
        run_comparison,
    )

    if args.report_only is not None:
        given = [
            flag
            for flag, value in (
                ("SPEC", args.spec),
                ("--data", args.data),
                ("--out", args.out),
                ("--seeds", args.seeds),
                ("--set", args.set),
                ("--views", args.views),
            )
            if value
        ]
        if given:
            raise CLIError(
                f"mvskit compare --report-only DIR rewrites the report from DIR/results.json "
                f"and trains nothing: drop {', '.join(given)}"
            )
        folder = Path(args.report_only)
        if not (folder / "results.json").is_file():
            raise CLIError(f"--report-only {folder}: no results.json in that folder")
        result = rewrite_report(folder)
    else:
        missing = [
            flag
            for flag, value in (("SPEC", args.spec), ("--data", args.data), ("--out", args.out))
            if not value
        ]
        if missing:
            raise CLIError(
                f"mvskit compare needs {', '.join(missing)} (or --report-only DIR to rewrite "
                f"a finished comparison's report)"
            )
        if args.jobs < 1:
            raise CLIError(f"--jobs must be at least 1, got {args.jobs}")
        spec = ComparisonSpec.load(args.spec)
        if args.set:
            spec = spec.updated(set=[*spec.set, *args.set])
        if args.seeds:
            spec = spec.updated(seeds=args.seeds)
        data = ComparisonData.from_synthetic(args.data, views=args.views)
        result = run_comparison(
            spec, data, args.out, jobs=args.jobs, progress=not args.quiet and args.jobs == 1
        )
    print()
    print(result.report.read_text(encoding="utf-8").split("## Mean")[0].strip())
    print(f"\nreport: {result.report}")
    return 0


register = command("compare", compare, HELP, arguments=_arguments)
