"""``mvskit eval depth|dtu|tnt``: score depth maps and point clouds."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from mvskit.cli.common import CLIError, add_switch, command, group, output_file, print_table


def add_json(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", type=output_file("--json"), help="write the results as JSON")


def _write_json(path: str | None, data: Any) -> None:
    if path:
        # lazy: a command imports its job's packages only when it runs (fast --help)
        from mvskit.evaluation.files import jsonable
        from mvskit.io.output import atomic_write_text

        atomic_write_text(path, json.dumps(jsonable(data), indent=2, allow_nan=False) + "\n")
        print(f"wrote {path}")


def _thresholds(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise CLIError(f"--thresholds {text!r}: expected comma-separated numbers") from None
    if not values:
        raise CLIError("--thresholds: give at least one value")
    return values


def eval_depth(args: argparse.Namespace) -> int:
    # lazy: a command imports its job's packages only when it runs (fast --help)
    from mvskit.evaluation.files import depth_pairs, evaluate_depth_files, find_region_scan
    from mvskit.evaluation.phenomena import scan_phenomena

    thresholds = _thresholds(args.thresholds)
    pairs = depth_pairs(args.pred, args.gt, args.mask, partial=args.partial)
    if args.regions and args.no_regions:
        raise CLIError("give either --regions DIR or --no-regions, not both")
    regions = None
    if args.regions:
        if not scan_phenomena(args.regions):
            raise CLIError(f"--regions {args.regions}: no masks/<phenomenon>/ folder there")
        regions = Path(args.regions)
    elif not args.no_regions:
        regions = find_region_scan(args.gt)
    result = evaluate_depth_files(pairs, thresholds, regions=regions)
    keys = [k for k in result["mean"] if k != "images"]
    if args.per_view:
        rows = [(r["view"], *(f"{r[k]:.4f}" for k in keys)) for r in result["images"]]
        print_table(rows, ("view", *keys))
        print()
    print_table(
        [(result["mean"]["images"], *(f"{result['mean'][k]:.4f}" for k in keys))], ("images", *keys)
    )
    if "regions" in result:
        print()
        print(f"by phenomenon region (masks in {result['regions_from']}/masks):")
        print_table(
            [
                (name, m["images"], m["pixels"], *(f"{m[k]:.4f}" for k in keys))
                for name, m in result["regions"].items()
            ],
            ("region", "images", "pixels", *keys),
        )
    print("ade in depth units; tde_X = % of valid pixels with |error| > X")
    _write_json(args.json, result)
    return 0


def eval_dtu(args: argparse.Namespace) -> int:
    # lazy: a command imports its job's packages only when it runs (fast --help)
    from mvskit.evaluation.dtu import DTUScanFiles
    from mvskit.evaluation.files import evaluate_dtu_file, file_number

    if bool(args.gt) == bool(args.gt_root):
        raise CLIError("give either --gt FILE (one cloud) or --gt-root DIR (DTU SampleSet layout)")
    if args.gt and len(args.pred) > 1:
        raise CLIError("--gt names one ground truth; give one prediction with it")
    if args.scan is not None and len(args.pred) > 1:
        raise CLIError("--scan names one scan; give one prediction with it")
    if args.gt_root and (args.obs_mask or args.plane):
        raise CLIError(
            "--obs-mask and --plane go with --gt; with --gt-root the scan's own ObsMask "
            "files are used"
        )
    options = {
        "downsample": args.downsample,
        "max_dist": args.max_dist,
        "patch": args.patch,
        "seed": args.seed,
    }
    results = []
    for pred in args.pred:
        if args.gt:
            files = (args.gt, args.obs_mask, args.plane)
            name = Path(pred).stem
        else:
            scan = args.scan if args.scan is not None else file_number(pred)
            if scan is None:
                raise CLIError(f"{pred}: cannot tell the scan from the name; give --scan")
            found = DTUScanFiles.find(args.gt_root, scan)
            files = (found.gt, found.obs_mask, found.plane)
            name = f"{scan:03d}"
        r = evaluate_dtu_file(pred, *files, vis_dir=args.vis, name=name, **options)
        r["name"] = name
        results.append(r)
        print(
            f"{name}: accuracy {r['accuracy']:.4f}  completeness {r['completeness']:.4f}  "
            f"overall {r['overall']:.4f} mm  ({r['seconds']:.1f} s)"
        )
    rows = [
        (
            r["name"],
            f"{r['accuracy']:.4f}",
            f"{r['completeness']:.4f}",
            f"{r['overall']:.4f}",
            r["counts"]["thinned"],
            r["counts"]["in_mask"],
        )
        for r in results
    ]
    mean = {k: sum(r[k] for r in results) / len(results) for k in ("accuracy", "completeness")}
    mean["overall"] = (mean["accuracy"] + mean["completeness"]) / 2
    if len(results) > 1:
        rows.append(
            ("mean", *(f"{mean[k]:.4f}" for k in ("accuracy", "completeness", "overall")), "", "")  # type: ignore[arg-type]
        )
    print_table(rows, ("scan", "acc (mm)", "comp (mm)", "overall (mm)", "thinned", "in mask"))
    _write_json(args.json, {"scans": results, "mean": mean})
    return 0


def eval_tnt(args: argparse.Namespace) -> int:
    # lazy: a command imports its job's packages only when it runs (fast --help)
    from mvskit.evaluation import tnt
    from mvskit.io.ply import read_ply

    if args.transform and args.traj:
        raise CLIError("give either --transform (a known 4x4) or --traj (to align), not both")
    files = tnt.TnTSceneFiles.find(args.scene_dir)
    tau = args.threshold if args.threshold is not None else tnt.SCENE_TAU.get(files.scene)
    if tau is None:
        raise CLIError(
            f"no threshold known for scene {files.scene!r} (known: {', '.join(tnt.SCENE_TAU)}); "
            f"give --threshold"
        )
    recon = read_ply(args.recon).xyz
    gt = read_ply(files.gt).xyz
    crop = tnt.load_crop(files.crop) if files.crop is not None else None
    transform = None
    if args.transform:
        transform = tnt.read_transform(args.transform)
    elif args.traj:
        if files.colmap_log is None or files.trans is None:
            raise CLIError(
                f"--traj needs {files.scene}_COLMAP_SfM.log and {files.scene}_trans.txt in "
                f"{args.scene_dir}"
            )
        traj = tnt.read_log(args.traj)
        mapping = None
        if files.mapping is not None and len(traj) > 1600:
            mapping = tnt.read_mapping(files.mapping)
        transform = tnt.trajectory_alignment(
            traj, tnt.read_log(files.colmap_log), tnt.read_transform(files.trans), mapping
        )
    refine = not args.no_refine and transform is not None
    r = tnt.tnt_eval(recon, gt, tau, transform=transform, crop=crop, refine=refine)
    print_table(
        [
            (
                files.scene,
                f"{tau:g}",
                f"{100 * r.precision:.2f}",
                f"{100 * r.recall:.2f}",
                f"{100 * r.fscore:.2f}",
                r.counts["recon"],
                r.counts["gt"],
            )
        ],
        ("scene", "tau", "precision %", "recall %", "F-score %", "points", "gt points"),
    )
    data = {
        "scene": files.scene,
        "recon": args.recon,
        "refined": refine,
        "cropped": crop is not None,
        **r.to_dict(),
        "histogram": r.histogram,
    }
    _write_json(args.json, data)
    return 0


DEPTH = (
    "Match prediction and ground-truth PFM files (or folders of them) by view number and "
    "report ade (mean |error|, depth units) and tde_X (% of valid pixels with |error| > X), "
    "averaged over images."
)
DTU = (
    "DTU point-cloud evaluation (0.2 mm thinning, ObsMask and plane masks when present, "
    "distances >= 20 mm dropped)."
)
TNT = (
    "Tanks and Temples toolbox evaluation: optional trajectory alignment and ICP "
    "refinement, crop, tau/2 voxels, P/R/F at tau."
)


def _depth_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("pred", help="predicted depth .pfm, or a folder of them (depth_est/)")
    p.add_argument("--gt", required=True, help="ground-truth .pfm or folder")
    p.add_argument("--mask", help="validity masks (PNG > 10, or PFM > 0.5); default gt > 0")
    p.add_argument("--thresholds", default="1,2,4,8,16", help="X values (default 1,2,4,8,16)")
    add_switch(p, "--per-view", "also print every view")
    add_switch(
        p,
        "--partial",
        "score only the views that have a prediction (default: every ground-truth view needs one)",
    )
    p.add_argument(
        "--regions",
        metavar="SCAN",
        help="scan folder with phenomenon masks (masks/<phenomenon>/<view:08d>.png); "
        "default: --gt's folder or the one above it, when it has such masks",
    )
    add_switch(p, "--no-regions", "no per-phenomenon breakdown")
    add_json(p)


def _dtu_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("pred", nargs="+", help="predicted .ply cloud(s), e.g. mvsnet001.ply")
    p.add_argument("--gt-root", help="DTU evaluation root: Points/stl/, ObsMask/")
    p.add_argument("--scan", type=int, help="scan number (default: from the file name)")
    p.add_argument("--gt", help="ground-truth .ply (instead of --gt-root)")
    p.add_argument("--obs-mask", help="with --gt: ObsMask<scan>_10.mat")
    p.add_argument("--plane", help="with --gt: Plane<scan>.mat")
    p.add_argument("--downsample", type=float, default=0.2, help="thinning spacing (mm)")
    p.add_argument("--max-dist", type=float, default=20.0, help="outlier cut (mm)")
    p.add_argument("--patch", type=float, default=60.0, help="inbound box margin (mm)")
    p.add_argument("--seed", type=int, default=0, help="seed of the thinning order")
    p.add_argument("--vis", help="write coloured distance clouds vis_<scan>_{d2s,s2d}.ply here")
    add_json(p)


def _tnt_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("recon", help="reconstruction .ply")
    p.add_argument("--scene-dir", required=True, help="folder <Scene> with <Scene>.ply, .json, ...")
    p.add_argument("--traj", help="the reconstruction's camera trajectory (.log) for alignment")
    p.add_argument("--transform", help="4x4 reconstruction-to-ground-truth transform (txt/json)")
    p.add_argument("--threshold", type=float, help="tau (default: the scene's)")
    add_switch(p, "--no-refine", "skip the ICP refinement")
    add_json(p)


register = group(
    "eval",
    "score depth maps (ade, tde) or point clouds (DTU, Tanks and Temples)",
    command(
        "depth",
        eval_depth,
        "ade and tde(X) of depth maps (PFM) against ground truth",
        DEPTH,
        arguments=_depth_arguments,
    ),
    command(
        "dtu",
        eval_dtu,
        "accuracy, completeness, overall (mm), DTU protocol",
        DTU,
        arguments=_dtu_arguments,
    ),
    command(
        "tnt",
        eval_tnt,
        "precision, recall, F-score at the scene threshold",
        TNT,
        arguments=_tnt_arguments,
    ),
    metavar="KIND",
)
