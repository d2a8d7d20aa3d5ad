"""``mvskit demo``: the main job. Renders a synthetic scene set with every MVS phenomenon
under control, runs the comparison a plugin registers as the demo (with the ICG plugin:
the ICG-MVSNet paper's Table 2, four variants) over several seeds, and prints what it
found. ``--budget`` scales the training recipe to the minutes a user can give it.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass
from pathlib import Path

from mvskit.cli.common import CLIError, command, output_folder, size_type

#: The recipe of a 15-minute run on two CPU cores (docs/compare.md gives its measured
#: wall time and noise level).
BASE_BUDGET_MINUTES = 15.0


HELP = "the main job: a module-swap comparison over seeds on synthetic phenomena"
DESCRIPTION = (__doc__ or "").replace("``", "'")


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--out",
        default="demo_out",
        type=output_folder("--out"),
        help="output folder (default demo_out/)",
    )
    p.add_argument(
        "--spec",
        default=None,
        help="a registered comparison to run instead of the demo (see mvskit plugins)",
    )
    p.add_argument(
        "--budget",
        type=float,
        default=BASE_BUDGET_MINUTES,
        metavar="MINUTES",
        help="compute minutes to spend; scales seeds, steps and scenes (default 15)",
    )
    p.add_argument("--scenes", type=int, default=10, help="scenes of the 15-minute recipe")
    p.add_argument("--steps", type=int, default=100, help="steps of the 15-minute recipe")
    p.add_argument(
        "--size",
        default=(64, 128),
        type=size_type(8),
        metavar="HxW",
        help="image size HxW (default 64x128; multiples of 64 avoid padding)",
    )
    p.add_argument(
        "--views", type=int, default=3, help="views per sample (reference and its best sources)"
    )
    p.add_argument("--jobs", type=int, default=2, help="training runs at once (default 2)")
    p.add_argument("--threads", type=int, default=2, help="torch threads in all (default 2)")
    p.add_argument("--quiet", action="store_true")


@dataclass(frozen=True)
class Recipe:
    """What the demo trains with: scenes rendered, steps per run, seeds per variant."""

    scenes: int
    steps: int
    seeds: int

    @classmethod
    def for_budget(cls, minutes: float, steps: int, scenes: int) -> Recipe:
        """The 15-minute recipe scaled to ``minutes`` of compute: up to twice the budget
        buys seeds (3 -> 5, tighter intervals), beyond that longer training with more
        scenes; below it, fewer steps (never fewer than 3 seeds)."""
        factor = minutes / BASE_BUDGET_MINUTES
        seeds = 3 if factor < 5 / 3 else 5
        run_factor = factor * 3 / seeds  # compute per run, relative to the base recipe
        return cls(
            scenes=max(scenes, round(scenes * math.sqrt(max(run_factor, 1.0)))),
            steps=max(20, round(steps * run_factor)),
            seeds=seeds,
        )


def demo(args: argparse.Namespace) -> int:
    # lazy: a command imports its job's packages only when it runs (fast --help)
    from mvskit.compare import ComparisonData, ComparisonSpec, run_comparison
    from mvskit.kernel.registry import get_registry
    from mvskit.synth import generate
    from mvskit.utils.atomic import atomic_write_text

    if args.budget <= 0:
        raise CLIError(f"--budget must be a positive number of minutes, got {args.budget}")
    if args.jobs < 1:
        raise CLIError(f"--jobs must be at least 1, got {args.jobs}")
    registry = get_registry()
    name = args.spec or registry.demo()
    recipe = Recipe.for_budget(args.budget, args.steps, args.scenes)
    out = Path(args.out)
    start = time.perf_counter()
    data_dir = out / "data"
    h, w = args.size
    if not (data_dir / "synth.json").is_file():
        print(
            f"rendering {recipe.scenes} synthetic scenes at {h}x{w} with every phenomenon "
            f"into {data_dir}"
        )
        generate(
            data_dir,
            scenes=recipe.scenes,
            views=5,
            size=(h, w),
            seed=0,
            phenomena="all",
            overwrite=data_dir.exists(),
            progress=not args.quiet,
        )
    local = out / f"{name}.yaml"
    if not local.is_file():
        atomic_write_text(local, registry.comparison(name).read_text(encoding="utf-8"))
    spec = ComparisonSpec.load(local)
    spec = spec.updated(
        set=[*spec.set, f"train.max_steps={recipe.steps}"],
        seeds=list(range(recipe.seeds)),
    )
    data = ComparisonData.from_synthetic(data_dir, views=args.views)
    print(
        f"comparing {', '.join(spec.variants)} ({recipe.seeds} seeds, {recipe.steps} steps, "
        f"{args.jobs} at a time) on {data.description}"
    )
    result = run_comparison(
        spec,
        data,
        out / "comparison",
        jobs=args.jobs,
        threads=max(1, args.threads // args.jobs),
        progress=not args.quiet and args.jobs == 1,
    )
    print()
    print(result.report.read_text(encoding="utf-8").split("## Mean")[0].strip())
    print(
        f"\nreport: {result.report} (plots in {result.out / 'plots'}); "
        f"{time.perf_counter() - start:.0f} s in all"
    )
    return 0


register = command("demo", demo, HELP, DESCRIPTION, arguments=_arguments)
