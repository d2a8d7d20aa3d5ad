"""DTU evaluation speed: ``mvskit eval dtu`` against the official DTUeval-python steps, in
one run.

    nice .venv/bin/python benchmarks/bench_dtu_eval.py --points 1000000 --threads 1

A synthetic case the size of the specification's timing is written to a temporary folder:
a prediction of 1 M points (950 k on a 200 x 200 mm surface with 0.25 mm noise, 50 k
outliers 3-45 mm off it), a ground truth of ``--points`` points on the same surface, an
all-true ``ObsMask`` at ``--mask-res`` (0.2 mm: about 190 MB, as in the specification's
run) and a plane ``.mat``. Both sides score the same files, end to end (reading the
clouds and masks included), with the same thinning order:

- ``benchmarks/dtu_eval_reference.py``: the official script's steps (open3d reading,
  scikit-learn KD-tree ``radius_neighbors`` and a per-point Python loop for the
  thinning, ``kneighbors`` for both distances, the visualisation clouds);
- ``mvskit.evaluation.evaluate_dtu_file`` (what ``mvskit eval dtu`` runs), once without and
  once with the visualisation clouds (``--vis``).

The runs alternate (``--repeats``), the medians are compared, and the metrics and counts
must be equal. The reference's breakdown is printed next to the figures the
specification measured for the official script. Every ratio is to a run in the same
process.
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
from scipy.io import savemat  # noqa: E402

from benchmarks import dtu_eval_reference  # noqa: E402
from benchmarks.ratio_table import medians, print_ratio_table  # noqa: E402
from mvskit.evaluation.dtu import dtu_eval  # noqa: E402
from mvskit.evaluation.files import evaluate_dtu_file  # noqa: E402
from mvskit.evaluation.thinning import thinning_order  # noqa: E402
from mvskit.io.ply import write_ply  # noqa: E402

#: the official script's figures (SPEC "Speed anchors"): shown, never divided by
SPEC_WALL = "16.2-16.8 s wall with 1 M GT, 24.2-24.7 s with 2.5 M GT (33 s on one core)"

#: the rows of the end-to-end table: run key, label
IMPLEMENTATIONS = (
    ("ref", "official DTUeval-python steps (dtu_eval_reference.py)"),
    ("mvskit", "mvskit eval dtu (no visualisation)"),
    ("mvskit_vis", "mvskit eval dtu --vis (the reference's outputs)"),
)


def surface(n: int, rng: np.random.Generator, jitter: float) -> np.ndarray:
    xy = rng.random((n, 2)) * 200 - 100
    z = 8 * np.sin(xy[:, 0] / 17) * np.cos(xy[:, 1] / 23) + rng.normal(scale=jitter, size=n)
    return np.c_[xy, z]


def write_case(folder: Path, gt_points: int, pred_points: int, mask_res: float) -> dict:
    rng = np.random.default_rng(0)
    gt = surface(gt_points, rng, 0.0)
    n_out = pred_points // 20
    pred = surface(pred_points - n_out, rng, 0.25)
    outliers = surface(n_out, rng, 0.0)
    outliers[:, 2] += rng.choice([-1.0, 1.0], n_out) * rng.uniform(3, 45, n_out)
    pred = np.concatenate([pred, outliers])
    lo, hi = gt.min(0) - 8, gt.max(0) + 8  # outliers leave the box, as they do on DTU
    shape = tuple(int(v) for v in np.ceil((hi - lo) / mask_res) + 1)
    write_ply(folder / "pred.ply", pred.astype(np.float32))
    write_ply(folder / "gt.ply", gt.astype(np.float32))
    savemat(
        folder / "ObsMask1_10.mat",
        {"ObsMask": np.ones(shape, dtype=bool), "BB": np.stack([lo, hi]), "Res": mask_res},
    )
    savemat(folder / "Plane1.mat", {"P": np.array([[0.0], [0.0], [1.0], [50.0]])})
    return {"pred": len(pred), "gt": len(gt), "mask": shape}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=1_000_000, help="ground-truth points")
    parser.add_argument("--pred-points", type=int, default=1_000_000)
    parser.add_argument("--mask-res", type=float, default=0.2, help="ObsMask voxel (mm)")
    parser.add_argument("--threads", type=int, default=1, help="KD-tree query threads, both sides")
    parser.add_argument("--repeats", type=int, default=1, help="alternating runs of each side")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        case = write_case(folder, args.points, args.pred_points, args.mask_res)
        mask_mb = np.prod(case["mask"]) / 1e6
        print(
            f"prediction {case['pred']} points, ground truth {case['gt']} points, ObsMask "
            f"{case['mask']} ({mask_mb:.0f} MB) at {args.mask_res} mm"
        )
        print(
            f"threads: {args.threads} (KD-tree queries on both sides, OMP/BLAS "
            f"{os.environ['OMP_NUM_THREADS']})"
        )
        print(f"reference KD-tree engine: {dtu_eval_reference.KD_BACKEND}")
        order = thinning_order(case["pred"], 0)
        # mvskit's compiled loops load from numba's cache (or compile, on a machine's
        # first run): done once before the timed runs, as a long evaluation would
        t0 = time.perf_counter()
        tiny = np.random.default_rng(1).random((500, 3))
        dtu_eval(tiny, tiny, downsample=0.2, workers=args.threads)
        print(f"mvskit warm-up (compiled loops loaded): {time.perf_counter() - t0:.2f} s")
        files = (folder / "pred.ply", folder / "gt.ply", folder / "ObsMask1_10.mat")
        plane = folder / "Plane1.mat"
        (folder / "vis_ref").mkdir()
        times: dict[str, list[tuple[float, float]]] = {"ref": [], "mvskit": [], "mvskit_vis": []}
        breakdown = []
        for _ in range(args.repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            mine = evaluate_dtu_file(*files, plane, order=order, workers=args.threads)
            times["mvskit"].append((time.perf_counter() - t0, time.process_time() - c0))
            t0, c0 = time.perf_counter(), time.process_time()
            timing: dict[str, float] = {}
            ref = dtu_eval_reference.evaluate(
                *files, plane, order, folder / "vis_ref", threads=args.threads, timing=timing
            )
            times["ref"].append((time.perf_counter() - t0, time.process_time() - c0))
            breakdown.append(timing)
            t0, c0 = time.perf_counter(), time.process_time()
            evaluate_dtu_file(
                *files,
                plane,
                vis_dir=folder / "vis_mvskit",
                name="001",
                order=order,
                workers=args.threads,
            )
            times["mvskit_vis"].append((time.perf_counter() - t0, time.process_time() - c0))
    med, cpu = medians(times)
    title = "end to end (files to metrics), median of the alternating runs:"
    print_ratio_table(med, cpu, IMPLEMENTATIONS, title=title, width=52, digits=2)
    parts = {k: statistics.median(b[k] for b in breakdown) for k in breakdown[0]}
    print("reference breakdown: " + ", ".join(f"{k} {v:.2f} s" for k, v in parts.items()))
    print(f"official script (SPEC, 2-core machine): {SPEC_WALL}")
    print(
        f"speed-up against the official steps in this run ({args.threads} thread(s)): "
        f"{med['ref'] / med['mvskit']:.1f}x wall, {cpu['ref'] / cpu['mvskit']:.1f}x CPU (no "
        f"visualisation); {med['ref'] / med['mvskit_vis']:.1f}x wall with it"
    )
    counts = mine["counts"]
    same = (
        mine["accuracy"] == ref["accuracy"]
        and mine["completeness"] == ref["completeness"]
        and counts["thinned"] == ref["thinned"]
        and counts["in_mask"] == ref["in_mask"]
        and counts["gt_above"] == ref["gt_above"]
    )
    print(
        f"metrics: mvskit acc {mine['accuracy']:.9f} comp {mine['completeness']:.9f} "
        f"overall {mine['overall']:.9f}; reference acc {ref['accuracy']:.9f} comp "
        f"{ref['completeness']:.9f} overall {ref['overall']:.9f}; "
        f"{'identical' if same else 'DIFFERENT'} ({counts['thinned']} thinned)"
    )
    if not same:
        print(f"counts: mvskit {counts}, reference {ref}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
