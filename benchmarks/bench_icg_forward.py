"""ICG-MVSNet forward: mvskit's network against the same weights run in the official op
structure (see ``icg_reference.py``), side by side, each in a fresh process.

    .venv/bin/python benchmarks/bench_icg_forward.py --size 512x640 --views 5 --threads 1 2

Prints time (warm-up, then median of repeats; wall and process CPU), peak RSS, parameters
and the ratios mvskit / reference-structure. ``--check`` first verifies on a small input
that both produce the same depths.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.icg_reference import build_mvskit, build_reference  # noqa: E402
from benchmarks.side_by_side import add_arguments, run_pairs, stage_agreement  # noqa: E402
from mvskit.profiling.forward import bench_batch  # noqa: E402


def check(size: tuple[int, int], views: int, config: str) -> bool:
    """Whether both structures choose the same depth at every pixel of every stage."""
    batch = bench_batch(size, views)
    ours, ref = build_mvskit(config), build_reference(config)
    ok = True
    for s, (same, err) in enumerate(stage_agreement(ours, ref, batch)):
        print(f"check stage {s + 1}: depth equal on {same:.2%} of pixels, max prob diff {err:.2e}")
        ok = ok and same == 1.0
    return ok


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="icg_mvsnet")
    add_arguments(parser)
    args = parser.parse_args()
    if args.check and not check((128, 192), args.views, args.config):
        print("check failed: the two structures choose different depths", file=sys.stderr)
        return 1
    run_pairs("benchmarks.icg_reference", [args.config], args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
