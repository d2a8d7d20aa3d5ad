"""``mvskit synth OUT``: render a synthetic dataset with exact ground truth."""

from __future__ import annotations

import argparse

from mvskit.cli.common import CLIError, add_overwrite, add_switch, command, output_folder, size_type

parse_size = size_type(8)


HELP = "render synthetic multi-view scenes with exact depth (MVSNet and DTU layouts)"


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "out", metavar="OUT", type=output_folder("OUT"), help="output folder (must not exist)"
    )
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
    p.add_argument(
        "--phenomena",
        default="",
        metavar="LIST",
        help="failure cases to put into the scenes, with a mask each: comma-separated "
        "textureless,repetitive,occlusion,thin,specular,exposure or 'all' (default none)",
    )
    p.add_argument(
        "--phenomena-settings",
        metavar="KEY=VALUE,...",
        help="their strengths, e.g. thin_rods=8,specular_strength=0.5 (fields of "
        "mvskit.synth.phenomena.PhenomenaSettings; see docs/synthetic.md)",
    )
    add_overwrite(p, "OUT, if an earlier `mvskit synth` wrote it and it holds nothing else")
    add_switch(p, "--quiet", "no progress bar")


def _settings(text: str | None) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in (text or "").split(","):
        if not item.strip():
            continue
        key, sep, value = item.partition("=")
        if not sep or not key.strip() or not value.strip():
            raise CLIError(f"--phenomena-settings {text!r}: expected KEY=VALUE[,KEY=VALUE...]")
        out[key.strip()] = value.strip()
    return out


def synth(args: argparse.Namespace) -> int:
    # lazy: a command imports its job's packages only when it runs (fast --help)
    from mvskit.synth import generate
    from mvskit.synth.phenomena import PhenomenaSettings, parse_phenomena

    phenomena = parse_phenomena(args.phenomena)
    settings = PhenomenaSettings.from_mapping(_settings(args.phenomena_settings))
    if args.phenomena_settings and not phenomena:
        raise CLIError("--phenomena-settings needs --phenomena")
    flags = ("scenes", "views", "size", "seed", "lights", "image_format", "overwrite")
    result = generate(
        args.out,
        **{flag: getattr(args, flag) for flag in flags},
        phenomena=phenomena,
        phenomena_settings=settings,
        progress=not args.quiet,
    )
    H, W = args.size
    print(f"wrote {len(result.scans)} scans x {args.views} views of {H}x{W} to {result.root}")
    print(f"  MVSNet test layout:  {result.mvs}   (dataset kind 'mvsnet')")
    print(f"  DTU training layout: {result.dtu}   (dataset kind 'dtu_train')")
    print(f"  ground-truth clouds: {result.root / 'points'}")
    print(f"  scan lists:          {result.root / 'lists'}")
    if phenomena:
        print(f"  phenomena masks:     <scan>/masks/<phenomenon>/ ({', '.join(phenomena)})")
    return 0


register = command("synth", synth, HELP, arguments=_arguments)
