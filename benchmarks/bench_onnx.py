"""ONNX Runtime against PyTorch: one network, one input, both backends side by side in
one process.

    .venv/bin/python benchmarks/bench_onnx.py --config icg_mvsnet --size 256x320 --threads 2

Builds the config with seeded random weights, exports it with ``mvskit.export.export_onnx``
(dynamic height and width), and then on one fixed input (the export's example geometry
at ``--size``, seeded random images) alternates the two backends ``--repeats`` times after
``--warmup`` runs each: PyTorch (``network(batch)`` under ``torch.inference_mode``, eval
mode) and onnxruntime (``OnnxRuntimeNetwork``, the CPU execution provider, the same
thread count, the graph optimisations onnxruntime applies by default). Prints the median
time of each, the ratio onnxruntime / PyTorch, and how closely the depths agree.

``--also FILE.onnx`` (repeatable) times other exported files of a network with the same
views in the same alternation, on the same input: the graph another mvskit revision or
another opset exported from the same seeded weights, say. Each gets a row and its depths'
agreement with the fresh export's.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", default="icg_mvsnet", help="preset or config file")
    p.add_argument("--size", default="256x320", help="HxW of the input")
    p.add_argument("--views", type=int, default=5)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--warmup", type=int, default=1)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument(
        "--also",
        action="append",
        default=[],
        metavar="FILE",
        help="another exported .onnx file to time alongside (repeatable)",
    )
    args = p.parse_args()
    for extra in args.also:
        if not Path(extra).is_file():
            p.error(f"--also {extra}: no such file")

    import numpy as np
    import torch

    import mvskit
    from mvskit.export import OnnxRuntimeNetwork, example_inputs, export_onnx
    from mvskit.kernel.records import MVSBatch

    torch.set_num_threads(args.threads)
    H, W = (int(v) for v in args.size.lower().split("x"))
    torch.manual_seed(0)
    network = mvskit.build_network(args.config).eval()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "model.onnx"
        start = time.perf_counter()
        report = export_onnx(network, path, views=args.views)
        export_s = time.perf_counter() - start
        ort_net = OnnxRuntimeNetwork(path, threads=args.threads)
        images, K, E, depth_range = example_inputs(network, args.views, (H, W), seed=1)
        batch = MVSBatch(images, K, E, depth_range)
        times: dict[str, list[float]] = {"pytorch": [], "onnxruntime": []}
        outputs = {}
        runners: dict[str, Any] = {"pytorch": network, "onnxruntime": ort_net}
        for extra in args.also:
            runners[extra] = OnnxRuntimeNetwork(extra, threads=args.threads)
            times[extra] = []
        for n in range(args.warmup + args.repeats):
            for name, runner in runners.items():
                with torch.inference_mode():
                    start = time.perf_counter()
                    out = runner(batch)
                    seconds = time.perf_counter() - start
                if n >= args.warmup:
                    times[name].append(seconds)
                outputs[name] = out.depth.numpy()
    ref, got = outputs["pytorch"], outputs["onnxruntime"]
    diff = np.abs(got - ref)
    rel = diff / np.abs(ref)
    t_pt = statistics.median(times["pytorch"])
    t_ort = statistics.median(times["onnxruntime"])
    print(
        f"{args.config}, {args.views} views at {H}x{W}, {args.threads} thread(s), "
        f"torch {torch.__version__}, onnxruntime {_ort_version()}, opset {report.opset}; "
        f"export took {export_s:.0f} s, {report.bytes / 2**20:.1f} MiB"
    )
    print("| backend | median s | ratio to PyTorch |")
    print("|---|---|---|")
    print(f"| PyTorch (eval, inference_mode) | {t_pt:.3f} | 1.00 |")
    print(f"| onnxruntime (CPU provider) | {t_ort:.3f} | {t_ort / t_pt:.2f} |")
    for extra in args.also:
        t = statistics.median(times[extra])
        print(f"| onnxruntime, {extra} | {t:.3f} | {t / t_pt:.2f} |")
    print(
        f"depth: max |difference| {diff.max():.3g} (relative {rel.max():.2g}), "
        f"{100 * (diff == 0).mean():.1f} % equal, {100 * (rel <= 1e-5).mean():.2f} % within "
        f"1e-5 relative; {args.repeats} repeats after {args.warmup} warm-up run(s), "
        f"alternating"
    )
    for extra in args.also:
        d = np.abs(outputs[extra] - got)
        print(
            f"{extra} against the fresh export: depth max |difference| {d.max():.3g}, "
            f"{100 * (d == 0).mean():.1f} % equal, "
            f"{100 * (d <= 1e-5 * np.abs(got)).mean():.2f} % within 1e-5 relative"
        )
    return 0


def _ort_version() -> str:
    import onnxruntime

    return str(onnxruntime.__version__)


if __name__ == "__main__":
    sys.exit(main())
