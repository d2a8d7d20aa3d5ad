"""The main job: a module-swap comparison on built-in synthetic scenes.

``bash scripts/demo.sh`` (or ``python -m mvskit.demo``) renders a small synthetic dataset
with exact ground truth, trains ICG-MVSNet and two variants — without Intra-View Fusion and
without Cross-View Aggregation — from scratch under identical conditions, tests them on
held-out scans (depth errors), fuses and scores their point clouds, measures their forward
time and memory, and writes a report with tables and plots. It takes a few minutes on two
CPU cores; re-running it continues in the same folder.
"""

from __future__ import annotations

import argparse
import sys
import time
from importlib import resources
from pathlib import Path

import torch

from mvskit.cli.common import size_type


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m mvskit.demo", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--out", default="demo_out", help="output folder (default demo_out/)")
    parser.add_argument("--scenes", type=int, default=10, help="synthetic scenes (20%% held out)")
    parser.add_argument(
        "--size",
        default=(64, 128),
        type=size_type(8),
        metavar="HxW",
        help="image size HxW (default 64x128; multiples of 64 avoid padding)",
    )
    parser.add_argument(
        "--views", type=int, default=3, help="views per sample (reference and its best sources)"
    )
    parser.add_argument("--steps", type=int, default=None, help="training steps per variant")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)

    from mvskit.compare import ComparisonData, ComparisonSpec, run_comparison
    from mvskit.synth import generate
    from mvskit.utils.atomic import atomic_write_text

    torch.set_num_threads(args.threads)
    out = Path(args.out)
    start = time.perf_counter()
    data_dir = out / "data"
    h, w = args.size
    if not (data_dir / "synth.json").is_file():
        print(f"rendering {args.scenes} synthetic scenes at {h}x{w} into {data_dir}")
        generate(
            data_dir,
            scenes=args.scenes,
            views=5,
            size=(h, w),
            seed=0,
            overwrite=data_dir.exists(),
            progress=not args.quiet,
        )
    spec_file = resources.files("mvskit") / "comparisons" / "icg_modules.yaml"
    local = out / "icg_modules.yaml"
    if not local.is_file():
        atomic_write_text(local, spec_file.read_text(encoding="utf-8"))
    spec = ComparisonSpec.load(local)
    if args.steps is not None:
        spec = spec.updated(set=[*spec.set, f"train.max_steps={args.steps}"])
    data = ComparisonData.from_synthetic(data_dir, views=args.views)
    print(f"comparing {', '.join(spec.variants)} on {data.description}")
    result = run_comparison(spec, data, out / "comparison", progress=not args.quiet)
    print()
    print(result.report.read_text(encoding="utf-8").split("## Variants")[0].strip())
    print(
        f"\nreport: {result.report} (plots in {result.out / 'plots'}); "
        f"{time.perf_counter() - start:.0f} s in all"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
