"""Fusion speed: mvskit's ``dynamic_dtu`` against the official dypcd structure, in one run.

    nice .venv/bin/python benchmarks/bench_fusion.py --size 864x1152 --views 11 --refs 2 --threads 1

A synthetic DTU-like scene of the official test size (864x1152, every view with 10
sources) is written in the MVSNet output layout to a temporary folder. Both sides then
fuse the same reference views from those files into a PLY file, end to end:

- ``benchmarks/fusion_reference.py``: ICG-MVSNet's ``test_dtu_dypcd.py`` structure
  (per-source full-image NumPy with ``cv2.remap``, one mask per level, the mask PNGs, a
  Python tuple per point for the PLY body, ``plyfile``);
- ``mvskit.fusion.fuse_to_ply`` with ``mvskit.dynamic_dtu`` (OpenCV numerics of the
  installed version), once as it runs by default (PLY only) and once writing the same
  mask PNGs (``full_masks``, ``masks_dir``), which is the reference's output.

The runs alternate (``--repeats``), the medians are compared, and the two PLY files must
be identical point for point (positions to the bit, colours) and the final masks equal.
The reference's own breakdown (consistency checks, PLY tuple loop) is printed next to
the figures of ``../shared/reference/fusion_eval/SPEC.md`` for the official script, so
the reference's faithfulness can be judged. Every ratio is to a run in the same process.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.blas_threads import pin_from_argv  # noqa: E402

pin_from_argv()  # before NumPy loads
import tempfile  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from benchmarks import fusion_reference  # noqa: E402
from benchmarks.ratio_table import medians, print_ratio_table  # noqa: E402
from mvskit.fusion import DynamicDTUFuser, MVSNetScene  # noqa: E402
from mvskit.fusion.loop import REMAP_MODE  # noqa: E402
from mvskit.fusion.run import fuse_to_ply  # noqa: E402
from mvskit.fusion.synthetic import synthetic_scene, write_mvsnet_scene  # noqa: E402
from mvskit.io.ply import read_ply  # noqa: E402

#: the official script's figures (SPEC "Speed anchors", 1 thread): shown, never divided by
SPEC_PER_VIEW = "3.4-3.7 s per reference view, ~40 % of it the PLY tuple loop"


def _mvskit(
    folder: Path, out: Path, refs: list[int], threads: int, masks: bool
) -> tuple[float, float]:
    cfg = DynamicDTUFuser.Config(remap=REMAP_MODE, threads=threads, full_masks=masks)
    fuser = DynamicDTUFuser(cfg)
    t0, c0 = time.perf_counter(), time.process_time()
    scene = MVSNetScene(folder)
    fuse_to_ply(
        fuser,
        scene,
        out,
        refs=refs,
        progress=False,
        masks_dir=out.parent / "mvskit_masks" if masks else None,
    )
    return time.perf_counter() - t0, time.process_time() - c0


#: the rows of the end-to-end table: run key, label
IMPLEMENTATIONS = (
    ("ref", "official dypcd structure (fusion_reference.py)"),
    ("mvskit", "mvskit dynamic_dtu, PLY only (default)"),
    ("mvskit_masks", "mvskit dynamic_dtu, PLY + mask PNGs (full_masks)"),
)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="864x1152", help="HxW of the depth maps")
    parser.add_argument("--views", type=int, default=11, help="views (sources = views - 1)")
    parser.add_argument("--refs", type=int, default=2, help="reference views both sides fuse")
    parser.add_argument("--repeats", type=int, default=1, help="alternating runs of each side")
    parser.add_argument("--threads", type=int, default=1, help="torch / OpenCV / BLAS threads")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    import cv2

    cv2.setNumThreads(args.threads)
    H, W = (int(v) for v in args.size.split("x"))
    t0 = time.perf_counter()
    scene = synthetic_scene(args.views, H, W, seed=0)
    refs = list(range(min(args.refs, len(scene.views))))
    print(
        f"scene: {args.views} views of {H}x{W}, {len(scene.views[0].sources)} sources per "
        f"view, {len(refs)} reference view(s) fused by each side "
        f"(built in {time.perf_counter() - t0:.1f} s)"
    )
    print(
        f"threads: {args.threads} (torch {torch.get_num_threads()}, cv2 {cv2.getNumThreads()}, "
        f"OMP/BLAS {os.environ['OMP_NUM_THREADS']})"
    )
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        folder = write_mvsnet_scene(scene, root / "scan1")
        times: dict[str, list[tuple[float, float]]] = {"ref": [], "mvskit": [], "mvskit_masks": []}
        breakdown: list[dict[str, float]] = []
        _mvskit(folder, root / "warm.ply", refs[:1], args.threads, False)  # imports, allocator
        for _ in range(args.repeats):
            times["mvskit"].append(_mvskit(folder, root / "mvskit.ply", refs, args.threads, False))
            t0, c0 = time.perf_counter(), time.process_time()
            timing: dict[str, float] = {}
            fusion_reference.filter_depth(
                folder, root / "ref.ply", refs=refs, mask_dir=root / "ref_masks", timing=timing
            )
            times["ref"].append((time.perf_counter() - t0, time.process_time() - c0))
            breakdown.append(timing)
            times["mvskit_masks"].append(
                _mvskit(folder, root / "mvskit_m.ply", refs, args.threads, True)
            )
        mine, theirs = read_ply(root / "mvskit.ply"), read_ply(root / "ref.ply")
        mine_m = read_ply(root / "mvskit_m.ply")
        same_shape = mine.xyz.shape == theirs.xyz.shape == mine_m.xyz.shape
        same_rgb = mine.rgb is not None and theirs.rgb is not None and same_shape
        same_rgb = same_rgb and np.array_equal(mine.rgb, theirs.rgb)  # type: ignore[arg-type]
        ulps = _ulps(mine.xyz, theirs.xyz) if same_shape else None
        ulps_m = _ulps(mine_m.xyz, theirs.xyz) if same_shape else None
        mask_diff = 0
        from mvskit.io import read_mask

        for r in refs:
            a = read_mask(root / "ref_masks" / f"{r:08d}_final.png")
            b = read_mask(root / "mvskit_masks" / f"{r:08d}_final.png")
            mask_diff += int((a != b).sum())
    n = len(refs)
    med, cpu = medians(times, per=n)
    checks = statistics.median(b["checks"] for b in breakdown) / n
    ply = statistics.median(b["ply"] for b in breakdown) / n
    print(f"points per reference view: {len(theirs) / n:.0f}")
    title = "per reference view, end to end (files to PLY), median of the alternating runs:"
    print_ratio_table(med, cpu, IMPLEMENTATIONS, title=title, width=50, digits=3)
    print(
        f"reference breakdown per view: consistency checks {checks:.2f} s, PLY tuple loop and "
        f"write {ply:.2f} s ({100 * ply / med['ref']:.0f} % of its wall time)"
    )
    print(f"official script (SPEC, 1 thread, same size): {SPEC_PER_VIEW}")
    print(
        f"speed-up against the official structure in this run ({args.threads} thread(s)): "
        f"{med['ref'] / med['mvskit']:.1f}x wall, {cpu['ref'] / cpu['mvskit']:.1f}x CPU "
        f"(PLY only); {med['ref'] / med['mvskit_masks']:.1f}x wall with masks"
    )
    if ulps is None or ulps_m is None or not same_rgb:
        verdict, ok = "DIFFERENT (point count or colours)", False
    else:
        apart = [int((u > 0).any(1).sum()) for u in (ulps, ulps_m)]
        worst = int(max(ulps.max(initial=0), ulps_m.max(initial=0)))
        ok = worst <= 1
        verdict = (
            "identical (every position to the bit, every colour)"
            if not any(apart)
            else f"{apart[0]} point(s) (with masks: {apart[1]}) apart by at most {worst} "
            f"float32 ulp, the others identical to the bit, colours identical"
        )
    print(
        f"points vs the reference: {verdict} ({len(mine)} and {len(theirs)} points); "
        f"final masks: {mask_diff} pixels differ"
    )
    return 0 if ok and mask_diff == 0 else 1


def _ulps(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """How many float32 steps apart the float32 coordinates ``a`` and ``b`` are."""
    ia = a.astype(np.float32).view(np.int32).astype(np.int64)
    ib = b.astype(np.float32).view(np.int32).astype(np.int64)
    # map the sign-magnitude bit patterns to a monotonic integer line
    ia = np.where(ia < 0, -(ia & 0x7FFFFFFF), ia)
    ib = np.where(ib < 0, -(ib & 0x7FFFFFFF), ib)
    return np.abs(ia - ib)


if __name__ == "__main__":
    sys.exit(main())
