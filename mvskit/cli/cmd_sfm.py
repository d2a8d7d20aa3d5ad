"""``mvskit sfm IMAGES OUT``: structure-from-motion from photos (pycolmap) to an
MVSNet-format scan."""

from __future__ import annotations

import argparse
from typing import Any

from mvskit.cli.common import (
    CLIError,
    add_scan_import_arguments,
    add_switch,
    command,
    print_views,
    scan_import_options,
)

# the choices of mvskit.colmap.pairs and mvskit.colmap.sfm, spelled out so that --help does
# not import them (tests/sfm/test_sfm_cli.py checks that they agree)
HELP = "structure-from-motion from photos (pycolmap) to an MVSNet-format scan"
DESCRIPTION = (
    "Extract SIFT features, match image pairs, map incrementally, undistort "
    "to pinhole cameras and import the model as an MVSNet scan OUT/<scan>/ (view "
    "selection and depth ranges from the sparse points), ready for `mvskit infer "
    "--data OUT`. Needs pycolmap (pip install 'mvskit[sfm]'). See docs/sfm.md."
)


MATCHING_MODES = ("auto", "exhaustive", "sequential")
AUTO_EXHAUSTIVE_MAX = 100
CAMERA_MODES = ("auto", "single", "per_image")


def sfm_options(args: argparse.Namespace) -> Any:
    """The :class:`~mvskit.colmap.sfm.SfmOptions` of the arguments :func:`add_sfm_arguments`
    adds (``mvskit reconstruct --images`` reads the same)."""
    # lazy: a command imports its job's packages only when it runs (fast --help)
    from mvskit.colmap.sfm import SfmOptions

    try:
        return SfmOptions(
            matching=args.matching,
            overlap=args.overlap,
            camera_model=args.camera_model,
            camera_mode=args.camera_mode,
            max_image_size=args.max_image_size,
            max_features=args.max_features,
            peak_threshold=args.peak_threshold,
            min_matches=args.min_matches,
            init_min_tri_angle=args.init_min_tri_angle,
            abs_pose_min_inliers=args.abs_pose_min_inliers,
            num_threads=args.threads,
            seed=args.sfm_seed,
            allow_partial=args.allow_partial,
            verbose=args.verbose,
            **scan_import_options(args),
        )
    except ValueError as exc:
        raise CLIError(str(exc)) from None


def run_sfm_command(
    args: argparse.Namespace, out: Any, scan: str | None = None, overwrite: bool = False
) -> Any:
    """Runs :func:`~mvskit.colmap.sfm.run_sfm` on ``args.images`` into ``out`` with the
    options of :func:`add_sfm_arguments` (and ``args.no_progress``); its errors become
    :class:`CLIError` (one line, exit status 2). Returns the report."""
    # lazy: a command imports its job's packages only when it runs (fast --help)
    from mvskit.colmap.sfm import SfmError, run_sfm

    options = sfm_options(args)
    try:
        return run_sfm(
            args.images,
            out,
            options,
            scan=scan,
            overwrite=overwrite,
            progress=not args.no_progress,
        )
    except SfmError as exc:
        raise CLIError(str(exc)) from None
    except FileExistsError as exc:
        raise CLIError(f"{exc} (pass --overwrite to replace it)") from None


def sfm(args: argparse.Namespace) -> int:
    report = run_sfm_command(args, args.out, args.scan, overwrite=args.overwrite)
    print_views(report.views)
    if report.unregistered:
        print(
            f"warning: {len(report.unregistered)} images did not register and were left "
            f"out: {', '.join(report.unregistered)}"
        )
    if report.cropped_to is not None:
        h, w = report.cropped_to
        print(
            f"note: the undistorted images differ in size and were cropped (bottom, right) "
            f"to {h}x{w}, the size they share; photos of one size and orientation lose least"
        )
    timing = ", ".join(f"{k} {v:.1f} s" for k, v in report.seconds.items())
    print(
        f"registered {len(report.registered)} of {len(report.images)} images "
        f"({report.matching} matching, {report.verified_pairs} of {report.pairs} pairs "
        f"verified); {report.points} points, mean reprojection error "
        f"{report.reprojection_error:.3g} px; {timing}"
    )
    print(
        f"wrote {report.scan_dir} (dataset root {report.out}, kind mvsnet; units are the "
        f"reconstruction's, up to scale): mvskit infer CHECKPOINT --data {report.out} ..."
    )
    return 0


def add_sfm_arguments(p: argparse.ArgumentParser, seed_flag: str = "--seed") -> None:
    """Every option of structure-from-motion and of its MVSNet import, except the images,
    the output, ``--scan``, ``--overwrite`` and ``--no-progress``. The seed is read from
    ``args.sfm_seed``; ``seed_flag`` names it where a command has a ``--seed`` of its own
    (``mvskit reconstruct``: ``--sfm-seed``)."""
    g = p.add_argument_group("structure-from-motion (pycolmap)")
    g.add_argument(
        "--matching",
        choices=MATCHING_MODES,
        default="auto",
        help=f"image pairs to match: every pair, or each image with its next --overlap "
        f"ones in name order (auto: exhaustive up to {AUTO_EXHAUSTIVE_MAX} images)",
    )
    g.add_argument(
        "--overlap", type=int, default=10, help="sequential matching: neighbours (default 10)"
    )
    g.add_argument(
        "--camera-model",
        default="SIMPLE_RADIAL",
        help="COLMAP camera model to estimate (default SIMPLE_RADIAL); the output is pinhole",
    )
    g.add_argument(
        "--camera-mode",
        choices=CAMERA_MODES,
        default="auto",
        help="auto (COLMAP's default: a camera per image), single (one camera for all "
        "photos: one camera at a fixed zoom) or per_image (default auto)",
    )
    g.add_argument(
        "--max-image-size",
        type=int,
        help="SIFT on images downscaled to this long side (default COLMAP's 3200)",
    )
    g.add_argument(
        "--max-features", type=int, default=8192, help="SIFT features per image (default 8192)"
    )
    g.add_argument(
        "--peak-threshold",
        type=float,
        default=0.02 / 3,
        help="SIFT contrast threshold; lower finds more features in weak texture (default 0.00667)",
    )
    g.add_argument(
        "--min-matches",
        type=int,
        default=15,
        help="inliers a verified pair needs, and the mapper uses (default 15)",
    )
    g.add_argument(
        "--init-min-tri-angle",
        type=float,
        default=16.0,
        help="triangulation angle of the mapper's first pair, degrees (default 16; lower "
        "for photos taken from nearby positions)",
    )
    g.add_argument(
        "--abs-pose-min-inliers",
        type=int,
        default=30,
        help="2D-3D inliers an image needs to register (default 30)",
    )
    g.add_argument("--threads", type=int, default=-1, help="CPU threads (default -1: all)")
    g.add_argument(
        seed_flag, dest="sfm_seed", type=int, default=0, help="random seed of SfM (default 0)"
    )
    add_switch(g, "--allow-partial", "go on with the registered images when some do not register")
    add_switch(g, "--verbose", "show COLMAP's log")
    add_scan_import_arguments(p.add_argument_group("MVSNet import (as mvskit colmap2mvs)"))


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("images", metavar="IMAGES", help="folder of photos (not searched recursively)")
    p.add_argument("out", metavar="OUT", help="output dataset root (must not exist)")
    p.add_argument(
        "--scan",
        help="name of the scan folder in OUT (default: the name of IMAGES, or of its parent "
        "when IMAGES is called images)",
    )
    add_switch(p, "--overwrite", "replace OUT if it exists")
    add_switch(p, "--no-progress", "no progress bars")
    add_sfm_arguments(p)


register = command("sfm", sfm, HELP, DESCRIPTION, arguments=_arguments)
