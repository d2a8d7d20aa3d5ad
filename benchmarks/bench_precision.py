"""What reduced-precision inference does to the result: the trained ICG-MVSNet fixture run
at float32 and at each lower precision, side by side in one process.

    .venv/bin/python benchmarks/bench_precision.py --precision bf16 fp16 --threads 1

For each precision: the fraction of final depths equal to float32's and within 0.5 % of
them, the mean absolute depth error against the fixture's ground truth (``gt.pt``) and the
fraction of pixels within 2 mm / 4 mm of it, and the median forward time (alternating
precisions, so load changes hit all alike) with its ratio to float32. The fixture root
is ``MVSKIT_REFERENCE_DIR`` (default ``../shared/reference``); sizes come from the files.
Speed at larger inputs against the official op structure: ``bench_icg_forward.py
--precision fp32 bf16``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import mvskit  # noqa: E402
from mvskit.network.checkpoint import convert_checkpoint  # noqa: E402
from tests.parity.official import batch_from_official  # noqa: E402


def fixture_root() -> Path:
    return Path(os.environ.get("MVSKIT_REFERENCE_DIR", ROOT.parent / "shared" / "reference"))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fixture", default="icg_mvsnet_trained")
    parser.add_argument("--precision", nargs="+", default=["bf16"], choices=("bf16", "fp16"))
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    folder = fixture_root() / args.fixture
    load = lambda name: torch.load(folder / name, map_location="cpu", weights_only=True)  # noqa: E731
    inputs, gt = load("inputs.pt"), load("gt.pt")
    with tempfile.TemporaryDirectory() as tmp:
        ckpt, _ = convert_checkpoint("icg-official", folder / "checkpoint.pth", Path(tmp) / "n")
        net = mvskit.load_network(ckpt).eval()
    batch = batch_from_official(inputs)
    precisions = ["fp32", *args.precision]
    depth: dict[str, torch.Tensor] = {}
    times: dict[str, list[float]] = {p: [] for p in precisions}
    with torch.inference_mode():
        for i in range(args.repeats + 1):  # the first round warms up
            for p in precisions:
                net.set_precision(p)
                t0 = time.perf_counter()
                depth[p] = net(batch).depth
                if i:
                    times[p].append(time.perf_counter() - t0)
    ref = depth["fp32"]
    g, m = gt["gt_depth"], gt["gt_mask"]
    B, H, W = ref.shape
    print(
        f"{folder.name}: B={B}, V={batch.num_views}, {H}x{W}, {torch.get_num_threads()} "
        f"thread(s), median of {args.repeats} forwards"
    )
    head = f"{'precision':<10}{'=fp32':>8}{'<=0.5%':>8}{'MAE mm':>9}{'<2mm':>7}{'<4mm':>7}"
    print(head + f"{'median s':>10}{'time ratio':>12}")
    base = statistics.median(times["fp32"])
    for p in precisions:
        d = depth[p]
        err = (d - g).abs()[m]
        rel = ((d - ref).abs() / ref.abs()) <= 0.005
        t = statistics.median(times[p])
        print(
            f"{p:<10}{(d == ref).float().mean().item():>8.1%}{rel.float().mean().item():>8.1%}"
            f"{err.mean().item():>9.2f}{(err < 2).float().mean().item():>7.1%}"
            f"{(err < 4).float().mean().item():>7.1%}{t:>10.3f}{t / base:>12.2f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
