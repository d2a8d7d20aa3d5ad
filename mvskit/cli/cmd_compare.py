"""``mvskit compare SPEC --data DIR --out OUT``."""

from __future__ import annotations

import argparse

from mvskit.cli.common import add_command


def compare(args: argparse.Namespace) -> int:
    from mvskit.compare import ComparisonData, ComparisonSpec, run_comparison

    spec = ComparisonSpec.load(args.spec)
    if args.set:
        spec = spec.updated(set=[*spec.set, *args.set])
    if args.seeds:
        spec = spec.updated(seeds=args.seeds)
    data = ComparisonData.from_synthetic(args.data, views=args.views)
    result = run_comparison(spec, data, args.out, progress=not args.quiet)
    print()
    print(result.report.read_text(encoding="utf-8").split("## Variants")[0].strip())
    print(f"\nreport: {result.report}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "compare",
        compare,
        "train, test, fuse, score and profile the variants "
        "of a comparison spec, and report the differences",
    )
    p.add_argument("spec", help="comparison spec (YAML)")
    p.add_argument(
        "--data",
        required=True,
        help="a `mvskit synth` folder (train on its lists/train.txt scans, test on lists/val.txt)",
    )
    p.add_argument("--out", required=True, help="output folder (re-running continues it)")
    p.add_argument("--views", type=int, help="views per sample (default: the dataset's)")
    p.add_argument("--seeds", type=int, nargs="+", help="replace the spec's seeds")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override applied to every variant (e.g. train.max_steps=100)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars")
