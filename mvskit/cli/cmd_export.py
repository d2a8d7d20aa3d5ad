"""``mvskit export CHECKPOINT --format onnx OUT.onnx``: a network for runtimes outside
Python."""

from __future__ import annotations

import argparse

from mvskit.cli.common import CLIError, add_switch, command, size_type

HELP = (
    "export a checkpoint's network to ONNX (images, cameras, depth range -> depth, "
    "confidence; any height and width within the size multiple)"
)
DESCRIPTION = (
    "Export the network of an mvskit checkpoint to an ONNX file for "
    "onnxruntime and other runtimes (the signature, opset and what does not export: "
    "docs/deploy.md). The file carries the checkpoint's model card (`mvskit info "
    "OUT.onnx`) and is checked with onnxruntime against PyTorch before the command "
    "returns. Run it with `mvskit infer --backend onnxruntime --model OUT.onnx`."
)


def export(args: argparse.Namespace) -> int:
    # lazy: a command imports its job's packages only when it runs (fast --help)
    from mvskit.export import export_onnx
    from mvskit.network.checkpoint import load_checkpoint, load_network

    if args.format != "onnx":
        raise CLIError(f"--format {args.format}: the only export format is onnx")
    if not args.output.lower().endswith(".onnx"):
        raise CLIError(f"OUT {args.output}: an ONNX file name ends in .onnx")
    card = load_checkpoint(args.checkpoint)["card"]
    network = load_network(args.checkpoint)
    report = export_onnx(
        network,
        args.output,
        views=args.views,
        opset=args.opset,
        example_size=args.example_size,
        dynamic=not args.static,
        card=card,
    )
    h, w = report.example_size
    sizes = (
        f"{h}x{w} only"
        if args.static
        else f"height and width any multiple of {report.size_multiple}"
    )
    print(
        f"wrote {report.path} ({report.bytes / 2**20:.1f} MiB, opset {report.opset}): "
        f"{report.views} views, {sizes}"
    )
    print(
        f"check on a {h}x{w} random input: onnxruntime's depths are "
        f"{100 * report.depth_close_fraction:.2f} % within 1e-4 relative of PyTorch's "
        f"({100 * report.depth_equal_fraction:.1f} % equal)"
    )
    return 0


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("checkpoint", metavar="CHECKPOINT", help="mvskit checkpoint")
    p.add_argument("output", metavar="OUT", help="the ONNX file to write (*.onnx)")
    p.add_argument("--format", default="onnx", choices=("onnx",), help="export format")
    p.add_argument(
        "--views",
        type=int,
        default=5,
        help="views per sample, reference included, the model takes (fixed; default 5)",
    )
    p.add_argument("--opset", type=int, default=18, help="ONNX opset (at least 16; default 18)")
    add_switch(
        p,
        "--static",
        "a graph of the example size only (needed where a component computes sizes "
        "with Python numbers: GeoMVSNet's frequency filter)",
    )
    p.add_argument(
        "--example-size",
        type=size_type(),
        metavar="HxW",
        help="size of the traced example input (multiples of the size multiple; default 2m x 3m)",
    )


register = command("export", export, HELP, DESCRIPTION, arguments=_arguments)
