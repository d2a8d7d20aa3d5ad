"""``mvskit infer CHECKPOINT --data DIR --out OUT``: depth and confidence of every view."""

from __future__ import annotations

import argparse
from typing import Any

from mvskit.cli.common import (
    CLIError,
    add_checkpoint_run_arguments,
    add_inference_flags,
    command,
    dataset_options,
    prepare_run_output,
    require_folder,
    scan_pairs,
)

HELP = "write depth and confidence maps of every view (MVSNet output layout, previews)"
DESCRIPTION = (
    "Run a checkpoint (trained, or converted with `mvskit convert`) over a "
    "dataset folder. Writes OUT/<scan>/{depth_est,confidence}/%08d.pfm, "
    "cams/%08d_cam.txt, images/%08d.jpg, pair.txt and previews/*.png."
)


def infer(args: argparse.Namespace) -> int:
    # lazy: a command imports its job's packages only when it runs (fast --help)
    import torch
    from torch.utils.data import DataLoader

    from mvskit.data import build_dataset, collate
    from mvskit.inference import run_inference
    from mvskit.network.checkpoint import load_network
    from mvskit.training.distributed import DistInfo, resolve_device

    require_folder(args.data, "--data")
    device = resolve_device(args.device, DistInfo())
    network: Any  # a CascadeMVSNet, or the onnxruntime adapter that stands in for one
    if args.backend == "onnxruntime":
        if args.model is None:
            raise CLIError(
                "--backend onnxruntime needs --model OUT.onnx (write one with `mvskit export`)"
            )
        if args.checkpoint is not None:
            raise CLIError("give CHECKPOINT or --backend onnxruntime --model OUT.onnx, not both")
        if args.precision != "fp32":
            raise CLIError(
                f"--precision {args.precision}: the onnxruntime backend runs the exported "
                "float32 graph (fp32 only)"
            )
        # lazy: onnxruntime is needed only for exported models
        from mvskit.export import load_onnx_network

        network = load_onnx_network(args.model, device).set_precision(args.precision)
    else:
        if args.checkpoint is None:
            raise CLIError("need CHECKPOINT (or --backend onnxruntime --model OUT.onnx)")
        if args.model is not None:
            raise CLIError("--model goes with --backend onnxruntime")
        network = load_network(args.checkpoint, map_location=device)
        network.set_precision(args.precision)
    dataset = build_dataset(args.kind, args.data, **dataset_options(args))
    if len(dataset) == 0:
        raise CLIError(f"{args.data}: the dataset has no samples ({dataset!r})")
    dataset = prepare_run_output(args, dataset, "infer")
    print(f"dataset: {dataset!r}")
    loader = DataLoader(
        dataset,
        batch_size=args.batch_size,
        num_workers=args.num_workers,
        collate_fn=collate,
        pin_memory=device.type == "cuda",
    )
    report = run_inference(
        network,
        loader,
        args.out,
        device=device,
        pairs=scan_pairs(dataset),
        confidence=args.confidence,
        previews=not args.no_previews,
        progress=not args.no_progress,
        total=len(dataset),
    )
    gib = 2**30
    print(
        f"wrote {report.views} views of {len(report.scans)} scan(s) to {report.out} in "
        f"{report.seconds:.1f} s ({report.views / max(report.seconds, 1e-9):.2f} views/s, "
        f"{torch.get_num_threads()} threads)"
    )
    memory = f"peak memory: {report.peak_rss_bytes / gib:.2f} GiB resident"
    if report.peak_cuda_bytes is not None:
        memory += f", {report.peak_cuda_bytes / gib:.2f} GiB allocated on {device}"
    print(memory)
    if report.metrics:
        print("depth errors: " + ", ".join(f"{k} {v:.4g}" for k, v in report.metrics.items()))
    return 0


def _arguments(p: argparse.ArgumentParser) -> None:
    add_checkpoint_run_arguments(p, checkpoint_optional=True)
    p.add_argument(
        "--backend",
        choices=("pytorch", "onnxruntime"),
        default="pytorch",
        help="run CHECKPOINT with PyTorch (default), or an exported model (--model) with "
        "onnxruntime; both write the same output layout",
    )
    p.add_argument(
        "--model",
        metavar="OUT.onnx",
        help="the ONNX file `mvskit export` wrote, for --backend onnxruntime",
    )
    p.add_argument(
        "--confidence",
        choices=("last", "product"),
        default="last",
        help="final-stage confidence, or the product of all stages' (Tanks and Temples)",
    )
    p.add_argument("--batch-size", type=int, default=1, help="samples per forward pass")
    add_inference_flags(p)


register = command("infer", infer, HELP, DESCRIPTION, arguments=_arguments)
