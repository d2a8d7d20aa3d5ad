"""``mvskit fuse SCENE [SCENE ...] --out OUT``: depth maps of a scene to a coloured PLY."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from mvskit.cli.common import (
    CLIError,
    add_overrides,
    add_overwrite,
    add_switch,
    command,
    output_file,
    output_path,
    prepare_output,
    print_table,
    require_folder,
    warn_empty,
)

DEFAULT_FUSER = "mvskit.dynamic_dtu"


HELP = "fuse a scene's depth maps (MVSNet output layout) into a coloured point cloud"
DESCRIPTION = (
    "Read SCENE/{depth_est,confidence}/%08d.pfm, cams/%08d_cam.txt, "
    "images/%08d.jpg and pair.txt (what `mvskit infer` writes) and fuse every "
    "reference view with a registered fuser into a binary PLY, written atomically. "
    "Fusers: mvskit.dynamic_dtu (default), mvskit.dynamic_tnt (--set scene=Horse, or "
    "scene=auto for the scene of each folder's name), "
    "mvskit.pcd; see docs/fusion.md."
)


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", nargs="+", metavar="SCENE", help="scene folder(s)")
    p.add_argument(
        "--out",
        required=True,
        type=output_path("--out"),
        help="output .ply (or a folder: <scene>.ply each)",
    )
    add_overwrite(p, "an earlier .ply (or the <scene>.ply files of a folder --out)")
    p.add_argument("--fuser", help=f"registered fuser name (default {DEFAULT_FUSER})")
    p.add_argument("--config", help="YAML file with a fusion: section (or a fuser mapping)")
    add_overrides(p)
    p.add_argument("--pair", help="pair file (default SCENE/pair.txt)")
    p.add_argument("--device", help="cpu, cuda, cuda:N or auto (default cpu)", default="cpu")
    p.add_argument("--threads", type=int, help="CPU threads for torch (default: torch's)")
    add_switch(p, "--masks", "also write SCENE/mask/*_{photo,geo,final}.png")
    p.add_argument(
        "--json",
        type=output_file("--json"),
        help="write a JSON report (per-view counts and mask fractions)",
    )
    add_switch(p, "--no-progress", "no progress bar")


def _device(name: str | None):
    # lazy: a command imports its job's packages only when it runs (fast --help)
    import torch

    if name in (None, "auto"):
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise CLIError(f"--device {name}: CUDA is not available on this machine")
    return device


def fuse(args: argparse.Namespace) -> int:
    # lazy: a command imports its job's packages only when it runs (fast --help)
    import torch

    from mvskit.fusion.build import build_fuser
    from mvskit.fusion.run import fuse_to_ply
    from mvskit.fusion.scene import MVSNetScene
    from mvskit.io.output import OutputFolder, atomic_write_text, scratch

    scenes = [require_folder(s, "SCENE") for s in args.scene]
    out = Path(args.out)
    if len(scenes) > 1 and out.suffix.lower() == ".ply" and not out.is_dir():
        raise CLIError(
            f"--out {out}: {len(scenes)} scenes are written to a folder (one <scene>.ply "
            f"each), not to one .ply file; give a folder, e.g. --out {out.with_suffix('')}"
        )
    to_folder = len(scenes) > 1 or out.is_dir() or args.out.endswith(("/", os.sep))
    if not to_folder and out.suffix.lower() != ".ply":
        raise CLIError(f"--out {out}: expected a .ply file (or a folder for several scenes)")
    if args.pair and len(scenes) > 1:
        raise CLIError("--pair names one pair file; give one scene with it")
    if args.config and args.fuser:
        raise CLIError("give either --fuser NAME or --config FILE (its fusion: section), not both")
    spec = args.config if args.config else (args.fuser or DEFAULT_FUSER)
    if args.threads:
        torch.set_num_threads(args.threads)
    overrides = [*args.overrides, *(["full_masks=true"] if args.masks else [])]
    fuser = build_fuser(spec, overrides, device=_device(args.device))
    # every scene's files are checked before any is fused
    loaded = [MVSNetScene(s, pair_file=args.pair) for s in scenes]
    if to_folder:
        seen: dict[str, Path] = {}
        for scene_dir, scene in zip(scenes, loaded):
            if scene.name in seen:
                raise CLIError(
                    f"{seen[scene.name]} and {scene_dir} would both be written to "
                    f"{out / (scene.name + '.ply')}; fuse them into different --out folders"
                )
            seen[scene.name] = scene_dir
    # and a fuser whose settings depend on the scene (scene: auto) knows each one
    fusers = [fuser.for_scene(scene.name) for scene in loaded]
    # earlier results are replaced only with --overwrite, and only if mvskit wrote them
    if to_folder:
        names = [f"{scene.name}.ply" for scene in loaded]
        marker = OutputFolder(out, "fuse")
        marker.prepare(names, overwrite=args.overwrite)
        marker.record(names)
    else:
        prepare_output(args.out, overwrite=args.overwrite, flag="--out", command="fuse")
    reports = []
    with scratch(out if to_folder else out.parent):
        for scene_dir, scene, scene_fuser in zip(scenes, loaded, fusers):
            target = out / f"{scene.name}.ply" if to_folder else out
            masks = scene_dir / "mask" if args.masks else None
            report = fuse_to_ply(
                scene_fuser, scene, target, progress=not args.no_progress, masks_dir=masks
            )
            reports.append((scene.name, report))
            print(
                f"{scene.name}: {report.points} points from {report.views} views in "
                f"{report.seconds:.1f} s -> {report.ply}"
            )
            warn_empty(scene.name, report)
    rows = [
        (name, r.views, r.points, f"{r.seconds:.1f}", f"{r.seconds / max(r.views, 1):.2f}")
        for name, r in reports
    ]
    print_table(rows, ("scene", "views", "points", "seconds", "s/view"))
    print(f"fuser: {fuser.component_name()} on {fuser.device} ({torch.get_num_threads()} threads)")
    if args.json:
        data = {
            "scenes": [{"scene": name, **r.to_dict()} for name, r in reports],
            "threads": torch.get_num_threads(),
        }
        atomic_write_text(args.json, json.dumps(data, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


register = command("fuse", fuse, HELP, DESCRIPTION, arguments=_arguments)
