"""``mvskit reconstruct CHECKPOINT --data DIR --out OUT``: inference, fusion and, where
ground truth exists, evaluation, in one command."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from mvskit.cli.cmd_sfm import add_sfm_arguments
from mvskit.cli.common import (
    CLIError,
    add_checkpoint_run_arguments,
    add_inference_flags,
    add_overrides,
    add_switch,
    command,
    dataset_options,
    prepare_run_output,
    print_table,
    require_folder,
    scan_pairs,
    warn_empty,
)

HELP = "inference, fusion and evaluation of a dataset in one command"
DESCRIPTION = (
    "Run a checkpoint over a dataset (as `mvskit infer`), fuse every scan "
    "(as `mvskit fuse`, into OUT/plys/<scan>.ply) and, where ground truth exists, score "
    "the depth maps (ade, tde) and the clouds (accuracy, completeness, overall, DTU "
    "protocol). Writes OUT/reconstruct.json."
)


DEFAULT_FUSER = "mvskit.dynamic_dtu"


def _gt_cloud(args: argparse.Namespace, scan: str) -> tuple[str, dict[str, Any]] | None:
    """The ground truth of a scan's cloud: ``(kind, files)`` or None."""
    # lazy: a command imports its job's packages only when it runs (fast --help)
    from mvskit.evaluation.dtu import DTUScanFiles
    from mvskit.evaluation.files import file_number

    if args.gt_root:
        number = file_number(scan)
        if number is None:
            raise CLIError(f"scan {scan!r}: no scan number for --gt-root")
        found = DTUScanFiles.find(args.gt_root, number)
        return "dtu", {
            "gt_path": found.gt,
            "obs_mask_path": found.obs_mask,
            "plane_path": found.plane,
        }
    folders = (
        [Path(args.gt_points)]
        if args.gt_points
        else [
            Path(args.data) / "points",
            Path(args.data).parent / "points",
        ]
    )
    for folder in folders:
        candidate = folder / f"{scan}.ply"
        if candidate.is_file():
            return "points", {"gt_path": candidate}
    if args.gt_points:
        raise CLIError(f"--gt-points {args.gt_points}: no {scan}.ply there")
    return None


def _sfm_data(args: argparse.Namespace) -> Path:
    """Runs ``mvskit sfm`` on ``--images`` into ``OUT/colmap`` (a dataset root), or reuses
    what an earlier run wrote there unless ``--redo-sfm``."""
    # lazy: a command imports its job's packages only when it runs (fast --help)
    from mvskit.cli.cmd_sfm import run_sfm_command

    root = Path(args.out) / "colmap"
    if (root / "sfm.json").is_file() and not args.redo_sfm:
        print(f"sfm: reusing {root} (pass --redo-sfm to run it again)")
        return root
    report = run_sfm_command(args, root, overwrite=args.redo_sfm)
    print(
        f"sfm: registered {len(report.registered)} of {len(report.images)} images, "
        f"{report.points} points; wrote {report.scan_dir}"
    )
    return root


def reconstruct(args: argparse.Namespace) -> int:
    # lazy: a command imports its job's packages only when it runs (fast --help)
    import torch
    from torch.utils.data import DataLoader

    from mvskit.data import build_dataset, collate
    from mvskit.evaluation.files import evaluate_dtu_file, jsonable
    from mvskit.fusion import MVSNetScene, build_fuser, fuse_to_ply
    from mvskit.inference import run_inference
    from mvskit.io.output import atomic_write_text
    from mvskit.network.checkpoint import load_network
    from mvskit.training.distributed import DistInfo, resolve_device

    if args.images:
        if args.data:
            raise CLIError("give --data DIR (a dataset) or --images DIR (photos), not both")
        args.data, args.kind = str(_sfm_data(args)), "mvsnet"
    elif not args.data:
        raise CLIError("give --data DIR (a dataset) or --images DIR (photos to run sfm on)")
    require_folder(args.data, "--data")
    if args.config and args.fuser:
        raise CLIError("give either --fuser NAME or --config FILE (its fusion: section), not both")
    device = resolve_device(args.device, DistInfo())
    network = load_network(args.checkpoint, map_location=device).set_precision(args.precision)
    stored = getattr(network.config, "fusion", None)
    spec = args.config or args.fuser or stored or DEFAULT_FUSER
    fuser = build_fuser(spec, args.overrides, device=device)
    confidence = args.confidence
    if confidence is None:  # what the fuser thresholds, as the official writers save it
        product = fuser.component_name() == "mvskit.dynamic_tnt" and getattr(
            fuser.config, "confidence", "auto"
        ) in ("auto", "given", "stage_product")
        confidence = "product" if product else "last"
    dataset = build_dataset(args.kind, args.data, **dataset_options(args))
    if len(dataset) == 0:
        raise CLIError(f"{args.data}: the dataset has no samples ({dataset!r})")
    for scan in getattr(dataset, "scans", ()):
        fuser.for_scene(scan)  # a scene-dependent fuser refuses unknown scenes before inference
    scans = list(getattr(dataset, "scans", ()))
    dataset = prepare_run_output(args, dataset, "reconstruct")
    out = Path(args.out)
    print(f"dataset: {dataset!r}")
    loader = DataLoader(dataset, batch_size=1, num_workers=args.num_workers, collate_fn=collate)
    inference = run_inference(
        network,
        loader,
        out,
        device=device,
        pairs=scan_pairs(dataset),
        confidence=confidence,
        previews=not args.no_previews,
        progress=not args.no_progress,
        total=len(dataset),
    )
    print(
        f"inference: {inference.views} views in {inference.seconds:.1f} s "
        f"(confidence: {confidence})"
    )
    summary: dict[str, Any] = {
        "checkpoint": str(args.checkpoint),
        "data": str(args.data),
        "threads": torch.get_num_threads(),
        "device": str(device),
        "inference": {
            "views": inference.views,
            "seconds": round(inference.seconds, 3),
            "confidence": confidence,
            "depth_metrics": inference.metrics,
        },
        "fuser": fuser.config.model_dump(mode="json"),
        "scans": [],
    }
    rows = []
    # with --resume, the scans an earlier run inferred are fused (again) too
    done = [s for s in scans if s not in inference.scans and (out / s / "pair.txt").is_file()]
    for scan in [*done, *inference.scans]:
        scene = MVSNetScene(out / scan)
        fused = fuse_to_ply(
            fuser, scene, out / "plys" / f"{scan}.ply", progress=not args.no_progress
        )
        warn_empty(scan, fused)
        entry: dict[str, Any] = {"scan": scan, "fusion": fused.to_dict()}
        gt = None if args.no_eval else _gt_cloud(args, scan)
        acc = comp = overall = "-"
        if gt is not None and fused.points > 0:
            kind, files = gt
            files["vis_dir"] = out / "vis" if args.vis else None
            result = evaluate_dtu_file(fused.ply, name=scan, seed=args.seed, **files)
            entry["evaluation"] = {"ground_truth": kind, **result}
            acc, comp, overall = (
                f"{result[k]:.4f}" for k in ("accuracy", "completeness", "overall")
            )
        summary["scans"].append(entry)
        rows.append((scan, fused.views, fused.points, f"{fused.seconds:.1f}", acc, comp, overall))
    print_table(rows, ("scan", "views", "points", "fusion s", "acc", "comp", "overall"))
    if inference.metrics:
        print("depth errors: " + ", ".join(f"{k} {v:.4g}" for k, v in inference.metrics.items()))
    report = out / "reconstruct.json"
    atomic_write_text(report, json.dumps(jsonable(summary), indent=2, allow_nan=False) + "\n")
    print(f"wrote {report}")
    return 0


def _arguments(p: argparse.ArgumentParser) -> None:
    add_checkpoint_run_arguments(p)
    # --data or --images (the shared --data is required in the other commands)
    next(a for a in p._actions if a.dest == "data").required = False
    p.add_argument(
        "--images",
        metavar="DIR",
        help="folder of photos: run `mvskit sfm` on it into OUT/colmap and use that as "
        "--data (docs/sfm.md)",
    )
    add_switch(p, "--redo-sfm", "with --images: run sfm again even where OUT/colmap exists")
    add_sfm_arguments(p, seed_flag="--sfm-seed")
    p.add_argument(
        "--confidence",
        choices=("last", "product"),
        help="confidence to save (default: what the fuser thresholds)",
    )
    p.add_argument(
        "--fuser",
        help=f"fuser name (default: the checkpoint config's fusion: section, else {DEFAULT_FUSER})",
    )
    p.add_argument("--config", help="YAML file with a fusion: section")
    add_overrides(p)
    p.add_argument(
        "--gt-points",
        help="folder of ground-truth clouds <scan>.ply (default: "
        "DATA/points or DATA/../points, as mvskit synth writes them)",
    )
    p.add_argument("--gt-root", help="DTU evaluation root (Points/stl, ObsMask) instead")
    p.add_argument("--seed", type=int, default=0, help="thinning order of the evaluation")
    add_switch(p, "--vis", "write distance-coloured clouds")
    add_switch(p, "--no-eval", "skip the cloud evaluation")
    add_inference_flags(p)


register = command("reconstruct", reconstruct, HELP, DESCRIPTION, arguments=_arguments)
