"""``mvskit bench CONFIG [CONFIG ...] --size HxW --views V``."""

from __future__ import annotations

import argparse
import itertools
import json
from dataclasses import asdict

from mvskit.cli.common import (
    CLIError,
    add_forward_timing,
    add_overrides,
    add_switch,
    command,
    output_file,
)
from mvskit.io.output import atomic_write_text
from mvskit.kernel.config import load_config
from mvskit.network.checkpoint import load_checkpoint
from mvskit.profiling.breakdown import Breakdown, format_breakdown
from mvskit.profiling.flops import nominal_peak
from mvskit.profiling.forward import cpu_description, format_results, run_isolated
from mvskit.utils import hugepages


def _arguments(p: argparse.ArgumentParser) -> None:
    what = "preset, config file or mvskit checkpoint; several are compared"
    p.add_argument("configs", nargs="+", metavar="CONFIG", help=what)
    add_forward_timing(
        p,
        threads=[1],
        precision_help="compute precisions to measure, each in its own process (default fp32)",
    )
    p.add_argument("--batch", type=int, default=1)
    p.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default cpu)")
    add_switch(
        p,
        "--profile",
        "also print where one forward's time goes, per stage and part and per operator",
    )
    add_switch(
        p,
        "--flops",
        "also count one forward's floating-point operations and print the rate and its "
        "share of the CPU's nominal peak",
    )
    p.add_argument("--warmup", type=int, default=1)
    p.add_argument(
        "--huge-pages",
        nargs="+",
        choices=["on", "off"],
        default=None,
        help="torch's huge-page CPU allocations (THP_MEM_ALLOC_ENABLE) to measure, each in "
        "its own process (default: as this command runs, on unless the variable says 0)",
    )
    p.add_argument(
        "--json", type=output_file("--json"), help="also write the results to this JSON file"
    )
    add_overrides(p)


def _is_checkpoint(config: str) -> bool:
    return config.endswith((".ckpt", ".pth", ".pt", ".safetensors"))


def bench(args: argparse.Namespace) -> int:
    size = args.size
    for flag, value, least in (
        ("--views", args.views, 2),
        ("--batch", args.batch, 1),
        ("--repeats", args.repeats, 1),
        ("--warmup", args.warmup, 0),
        *(("--threads", t, 1) for t in args.threads),
    ):
        if value < least:
            raise CLIError(f"{flag} {value}: must be at least {least}")
    checkpoints = [c for c in args.configs if _is_checkpoint(c)]
    if args.overrides and checkpoints:
        raise CLIError(
            f"--set applies to configs, not to the checkpoint(s) {', '.join(checkpoints)}, "
            f"which are measured as stored"
        )
    # each measurement runs in its own process; a bad checkpoint or config is refused here,
    # with its one-line message, not as a worker's traceback
    for config in args.configs:
        if _is_checkpoint(config):
            load_checkpoint(config)
        else:
            load_config(config, args.overrides)
    if args.device.startswith("cuda"):
        # lazy: torch is only needed to ask for the device
        import torch

        if not torch.cuda.is_available():
            raise CLIError(f"--device {args.device}: no CUDA device here")
    # the measurement processes inherit this command's setting unless asked otherwise
    settings = args.huge_pages or ["on" if hugepages.enabled() else "off"]
    results = []
    for config in args.configs:
        for precision in args.precision:
            for threads, huge in itertools.product(args.threads, settings):
                spec = {
                    "label": config,
                    "threads": threads,
                    "size": size,
                    "views": args.views,
                    "batch": args.batch,
                    "warmup": args.warmup,
                    "repeats": args.repeats,
                    "overrides": args.overrides,
                    "precision": precision,
                    "device": args.device,
                    "profile": args.profile,
                    "flops": args.flops,
                    "env": hugepages.environment(huge == "on"),
                }
                spec["checkpoint" if _is_checkpoint(config) else "config"] = config
                results.append(run_isolated(spec))
    print(
        f"forward at {size[0]}x{size[1]}, V={args.views}, B={args.batch}, eval, "
        f"inference_mode, {args.device}; {args.warmup} warm-up, median of {args.repeats}; "
        "one process each"
    )
    print(f"machine: {cpu_description()}")
    peak = nominal_peak() if args.flops else None
    if peak is not None:
        print(f"{peak.describe()}; convolutions and matrix products counted")
    print(format_results(results, baseline=0 if len(results) > 1 else None, peak=peak))
    for r in results:
        if r.breakdown is not None:
            print(f"\n{r.label}, {r.precision}, {r.threads} thread(s):")
            print(format_breakdown(Breakdown.from_dict(r.breakdown)))
    if args.json:
        atomic_write_text(args.json, json.dumps([asdict(r) for r in results], indent=2) + "\n")
    return 0


HELP = "measure forward time, peak memory and parameters"
register = command("bench", bench, HELP, arguments=_arguments)
