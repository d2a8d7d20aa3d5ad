"""Fusion speed: mvskit's vectorised dynamic DTU fusion against a per-source NumPy loop.

    .venv/bin/python benchmarks/bench_fusion.py --size 864x1152 --views 11 --refs 3 --threads 2

A synthetic DTU-like scene of the official test size (864x1152, every view with 10
sources) is fused with ``mvskit.dynamic_dtu``, then the same reference views are fused by
the straightforward per-source implementation (``mvskit.fusion.loop``: full-image NumPy
float64 per source, ``cv2.remap``, the official scripts' structure) in the same run. The
script prints the seconds per reference view of both and their ratio, checks that the
masks and points are identical. Every ratio is to a run in the same process, never to a
figure typed in from elsewhere.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mvskit.fusion import DynamicDTUFuser  # noqa: E402
from mvskit.fusion.loop import REMAP_MODE, loop_fuse_view  # noqa: E402
from mvskit.fusion.run import fuse_to_ply  # noqa: E402
from mvskit.fusion.synthetic import synthetic_scene  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="864x1152", help="HxW of the depth maps")
    parser.add_argument("--views", type=int, default=11, help="views (sources = views - 1)")
    parser.add_argument("--refs", type=int, default=3, help="reference views mvskit fuses")
    parser.add_argument("--loop-refs", type=int, default=1, help="reference views of the loop")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--precision", default="float64", choices=("float64", "float32"))
    parser.add_argument("--chunk", type=int, default=None, help="chunk_pixels (default: auto)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    H, W = (int(v) for v in args.size.split("x"))
    t0 = time.perf_counter()
    scene = synthetic_scene(args.views, H, W, seed=0)
    views = scene.views
    print(
        f"scene: {args.views} views of {H}x{W}, {len(views[0].sources)} sources per view "
        f"(built in {time.perf_counter() - t0:.1f} s)"
    )
    cfg = DynamicDTUFuser.Config(
        precision=args.precision, chunk_pixels=args.chunk, remap=REMAP_MODE
    )  # the installed OpenCV's numerics, which the loop uses
    fuser = DynamicDTUFuser(cfg, device=args.device)
    refs = list(range(min(args.refs, len(views))))
    fuser.fuse_reference(views, refs[0])  # warm-up (allocator, kernels)

    t0, c0 = time.perf_counter(), time.process_time()
    results = [fuser.fuse_reference(views, r) for r in refs]
    if args.device.startswith("cuda"):
        torch.cuda.synchronize()
    fuse_s = (time.perf_counter() - t0) / len(refs)
    fuse_cpu = (time.process_time() - c0) / len(refs)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        report = fuse_to_ply(fuser, views, Path(tmp) / "cloud.ply", refs=refs, progress=False)
        total_s = (time.perf_counter() - t0) / len(refs)
    points = sum(len(r.points) for r in results)

    loop_refs = refs[: max(0, args.loop_refs)]
    loop_s = float("nan")
    differ = 0
    max_xyz = 0.0
    if loop_refs:
        t0 = time.perf_counter()
        for r in loop_refs:
            v = views[r]
            sources = [
                (views[s].depth.numpy(), views[s].K.numpy(), views[s].cam_from_world.numpy())
                for s in v.sources
            ]
            loop = loop_fuse_view(
                v.depth.numpy(),
                v.K.numpy(),
                v.cam_from_world.numpy(),
                v.confidence.numpy(),
                v.image.numpy(),
                sources,
                fuser.levels(len(sources)),
                cfg.conf,
                zero_z=fuser.zero_z,
                keep_confident=cfg.keep_confident,
            )
            mine = results[refs.index(r)]
            differ += int((mine.final_mask.cpu().numpy() != loop.final_mask).sum())
            if mine.final_mask.cpu().numpy().tolist() == loop.final_mask.tolist():
                max_xyz = max(
                    max_xyz, float(np.abs(mine.points.xyz.cpu().numpy() - loop.xyz).max())
                )
        loop_s = (time.perf_counter() - t0) / len(loop_refs)

    print(f"threads: {torch.get_num_threads()}, device: {args.device}, precision: {args.precision}")
    print(f"points per reference view: {points / len(refs):.0f}")
    print()
    print(f"{'implementation':52s} {'s / ref view':>12s} {'ratio':>8s}")
    print(f"{'mvskit dynamic_dtu, consistency + points':52s} {fuse_s:12.3f} {'1.00':>8s}")
    print(
        f"{'mvskit dynamic_dtu, end to end (masks, PLY file)':52s} {total_s:12.3f} "
        f"{total_s / fuse_s:8.2f}"
    )
    if loop_refs:
        print(
            f"{'per-source NumPy loop, same run (measured)':52s} {loop_s:12.3f} "
            f"{loop_s / fuse_s:8.2f}"
        )
    print()
    print(f"mvskit CPU time per ref view: {fuse_cpu:.3f} s (process time, all threads)")
    if loop_refs:
        print(f"speed-up against the per-source loop in this run: {loop_s / fuse_s:.1f}x")
        same = "identical" if differ == 0 else f"{differ} final-mask pixels differ"
        print(
            f"results vs the loop on {len(loop_refs)} view(s): masks {same}, "
            f"max |xyz difference| {max_xyz:.2e} mm"
        )
    print(f"PLY: {report.points} points written in total")
    return 0


if __name__ == "__main__":
    sys.exit(main())
