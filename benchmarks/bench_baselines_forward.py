"""MVSTER and GeoMVSNet forward: mvskit's networks against the same weights run in the
official implementations' op structure (see ``baselines_reference.py``), side by side, each
in a fresh process.

    .venv/bin/python benchmarks/bench_baselines_forward.py --size 512x640 --views 5 --threads 1 2

Prints per config and thread count the time (warm-up, then median of repeats; wall and
process CPU), peak RSS, parameters and the ratios mvskit / reference-structure.
``--check`` first verifies on a small input that both choose the same depths, with batch
norms calibrated on that input (:func:`~benchmarks.baselines_reference.calibrate`) so that
the probability volumes are decisive.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.baselines_reference import (  # noqa: E402
    CONFIGS,
    build_mvskit,
    build_reference,
    calibrate,
)
from benchmarks.side_by_side import add_arguments, run_pairs, stage_agreement  # noqa: E402
from mvskit.profiling.forward import bench_batch  # noqa: E402

#: Least fraction of pixels with the same depth at stages after the first (the first must
#: agree everywhere): a later stage may flip a few near-tie pixels, whose windows then
#: differ in the stages after it.
MIN_EQUAL = 0.995


def compare(size: tuple[int, int], views: int, config: str) -> list[tuple[float, float]]:
    """Per stage, the fraction of pixels where both structures choose the same depth and
    the largest probability difference."""
    batch = bench_batch(size, views)
    ours, ref = build_mvskit(config), build_reference(config)
    calibrate(ours, batch)
    return stage_agreement(ours, ref, batch)


def check(size: tuple[int, int], views: int, config: str) -> bool:
    """Whether both structures choose the same depths (stage 1 everywhere, later stages on
    at least :data:`MIN_EQUAL` of the pixels)."""
    ok = True
    for s, (same, err) in enumerate(compare(size, views, config)):
        print(
            f"check {config} stage {s + 1}: depth equal on {same:.2%} of pixels, "
            f"max prob diff {err:.2e}"
        )
        ok = ok and same >= (1.0 if s == 0 else MIN_EQUAL)
    return ok


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", nargs="+", choices=CONFIGS, default=list(CONFIGS))
    add_arguments(parser)
    args = parser.parse_args()
    if args.check:
        failed = [c for c in args.config if not check((128, 192), args.views, c)]
        if failed:
            print(
                f"check failed ({', '.join(failed)}): the two structures choose different depths",
                file=sys.stderr,
            )
            return 1
    run_pairs("benchmarks.baselines_reference", args.config, args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
