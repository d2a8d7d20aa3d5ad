"""``mvskit synth OUT``: render a synthetic dataset with exact ground truth."""

from __future__ import annotations

import argparse

from mvskit.cli.common import CLIError, add_command, size_type

parse_size = size_type(8)


def synth(args: argparse.Namespace) -> int:
    from mvskit.synth import generate

    try:
        result = generate(
            args.out,
            scenes=args.scenes,
            views=args.views,
            size=args.size,
            seed=args.seed,
            lights=args.lights,
            image_format=args.image_format,
            overwrite=args.overwrite,
            progress=not args.quiet,
        )
    except FileExistsError as exc:
        raise CLIError(f"{exc} (pass --overwrite to replace it)") from None
    H, W = args.size
    print(f"wrote {len(result.scans)} scans x {args.views} views of {H}x{W} to {result.root}")
    print(f"  MVSNet test layout:  {result.mvs}   (dataset kind 'mvsnet')")
    print(f"  DTU training layout: {result.dtu}   (dataset kind 'dtu_train')")
    print(f"  ground-truth clouds: {result.root / 'points'}")
    print(f"  scan lists:          {result.root / 'lists'}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "synth",
        synth,
        "render synthetic multi-view scenes with exact depth (MVSNet and DTU layouts)",
    )
    p.add_argument("out", metavar="OUT", help="output folder (must not exist)")
    p.add_argument("--scenes", type=int, default=2, help="number of scenes (default 2)")
    p.add_argument("--views", type=int, default=5, help="views per scene (default 5)")
    p.add_argument(
        "--size",
        type=parse_size,
        default=(64, 80),
        metavar="HxW",
        help="image size (default 64x80)",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument(
        "--lights", type=int, default=7, help="lighting variants in the DTU layout (default 7)"
    )
    p.add_argument(
        "--image-format",
        choices=("png", "jpg"),
        default="png",
        help="test-layout image format (default png, lossless)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace OUT if it exists")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
