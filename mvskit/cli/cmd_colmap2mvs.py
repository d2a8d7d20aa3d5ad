"""``mvskit colmap2mvs COLMAP_DIR OUT``: a COLMAP sparse model to an MVSNet scan folder."""

from __future__ import annotations

import argparse

from mvskit.cli.common import (
    add_overwrite,
    add_scan_import_arguments,
    add_switch,
    command,
    output_folder,
    print_views,
    scan_import_options,
)


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "colmap_dir",
        metavar="COLMAP_DIR",
        help="model folder, or a folder with sparse/ (or sparse/0/) and images/",
    )
    p.add_argument(
        "out", metavar="OUT", type=output_folder("OUT"), help="output scan folder (must not exist)"
    )
    p.add_argument("--images", help="image folder (default: COLMAP_DIR/images)")
    add_switch(
        p, "--undistort", "undistort distorted camera models with OpenCV instead of refusing"
    )
    add_scan_import_arguments(p)
    add_overwrite(p, "OUT, if an earlier `mvskit colmap2mvs` wrote it and it holds nothing else")


def colmap2mvs(args: argparse.Namespace) -> int:
    # lazy: a command imports its job's packages only when it runs (fast --help)
    from mvskit.colmap.convert import colmap_to_mvs

    options = {flag: getattr(args, flag) for flag in ("images", "undistort", "overwrite")}
    views = colmap_to_mvs(args.colmap_dir, args.out, **options, **scan_import_options(args))
    print_views(views)
    print(
        f"wrote {len(views)} views to {args.out} (depth ranges: percentiles "
        f"{args.low:g}-{args.high:g} of the observed points, margin {args.margin:g})"
    )
    return 0


HELP = "convert a COLMAP sparse model (text or binary) to an MVSNet-format scan folder"
register = command("colmap2mvs", colmap2mvs, HELP, arguments=_arguments)
