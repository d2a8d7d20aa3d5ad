"""``mvskit data check DIR`` and ``mvskit data info DIR``: inspect a dataset folder."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from mvskit.cli.common import CLIError, add_dataset_selection, command, dataset_options, group


def _options(args: argparse.Namespace) -> dict[str, Any]:
    options = dataset_options(args)
    if args.num_views == 0:
        options["num_views"] = None
    if args.interval_scale is not None:
        options["interval_scale"] = args.interval_scale
    if args.depth_end is not None:
        options["depth_end"] = args.depth_end
    return options


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("dir", metavar="DIR", help="dataset root")
    add_dataset_selection(p)
    p.add_argument("--interval-scale", type=float, help="depth interval scale")
    p.add_argument(
        "--depth-end",
        choices=("arange", "half", "full", "file"),
        help="rule for the far end of the depth range",
    )


def _targets(root: Path, kind: str) -> list[tuple[Path, str]]:
    # lazy: a command imports its job's packages only when it runs (fast --help)
    from mvskit.data import detect_kind

    if not root.is_dir():
        raise CLIError(f"{root} is not a folder")
    if kind != "auto":
        return [(root, kind)]
    found = detect_kind(root)
    if found:
        return [(root, found)]
    children = [(p, k) for p in sorted(root.iterdir()) if p.is_dir() and (k := detect_kind(p))]
    if not children:
        raise CLIError(
            f"{root}: cannot tell the dataset layout; pass --kind (one of mvsnet, "
            "dtu_train, dtu_test, blendedmvs, tanks)"
        )
    return children


def check(args: argparse.Namespace) -> int:
    # lazy: a command imports its job's packages only when it runs (fast --help)
    from mvskit.data import build_dataset, check_dataset

    errors = warnings = 0
    for root, kind in _targets(Path(args.dir), args.kind):
        dataset = build_dataset(kind, root, strict=False, **_options(args))
        problems = check_dataset(dataset)
        print(f"{root}: {kind} layout, {len(dataset.scans)} scans, {len(dataset)} samples")
        for problem in problems:
            print(f"  {problem}")
        errors += sum(p.severity == "error" for p in problems)
        warnings += sum(p.severity == "warning" for p in problems)
    print(
        f"{errors} error{'s' if errors != 1 else ''}, "
        f"{warnings} warning{'s' if warnings != 1 else ''}"
    )
    return 1 if errors else 0


def info(args: argparse.Namespace) -> int:
    # lazy: a command imports its job's packages only when it runs (fast --help)
    from mvskit.data import build_dataset

    for root, kind in _targets(Path(args.dir), args.kind):
        dataset = build_dataset(kind, root, **_options(args))
        print(f"{root}: {kind} layout, {len(dataset.scans)} scans, {len(dataset)} samples")
        print(
            f"  scans: {', '.join(dataset.scans[:12])}{' ...' if len(dataset.scans) > 12 else ''}"
        )
        if len(dataset):
            s = dataset[0]
            near, far = (float(v) for v in s.depth_range)
            print(
                f"  first sample: {s.meta['scan']} views {s.meta['view_ids']}, images "
                f"{s.num_views}x3x{s.image_size[0]}x{s.image_size[1]}, depth range "
                f"[{near:.6g}, {far:.6g}], ground truth {'yes' if s.depth is not None else 'no'}"
            )
    return 0


CHECK = (
    "Read every camera, pair list, image and depth map of a dataset folder and report "
    "each problem with its file (malformed or non-finite cameras, singular intrinsics, "
    "inverted depth ranges, pairs naming missing views, missing or mis-sized images and "
    "depths). Exit 1 if there are errors."
)
INFO = (
    "Detect (or take) the layout of a dataset folder and print its scans, the number of "
    "samples and the shapes and depth range of the first sample."
)

register = group(
    "data",
    "inspect dataset folders (check every file, summarise)",
    command(
        "check",
        check,
        "report every problem of a dataset (exit 1 on errors)",
        CHECK,
        arguments=_common,
    ),
    command(
        "info",
        info,
        "layout, scans, samples and the first sample's shapes",
        INFO,
        arguments=_common,
    ),
)
