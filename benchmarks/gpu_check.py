"""The checks to run when a GPU is at hand, in one go (well under five minutes on one
recent GPU):

1. parity on the device: every official fixture found under ``MVSKIT_REFERENCE_DIR``
   (default ``../shared/reference``), converted and run at float32 with TF32 off; the
   fraction of final depths equal to the official ones and within 1e-3 of them;
2. the forward of the three presets at ``--size`` (default 1152x1600, the paper's DTU test
   size) with ``--views`` (5), float32 and bf16, each in a fresh process: time, CUDA
   allocator peak and resident memory;
3. ``--steps`` training steps of ICG-MVSNet with AMP (``train.amp``) at ``--train-size``:
   step time, loss, CUDA peak.

    python benchmarks/gpu_check.py                      # on the GPU machine
    .venv/bin/python benchmarks/gpu_check.py --device cpu --size 64x96 --train-size 64x96

``benchmarks/gpu_check.sh`` prepares the packages such a machine lacks and runs this.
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
from mvskit.profiling.forward import format_results, run_isolated  # noqa: E402
from tests.parity.official import batch_from_official  # noqa: E402

#: fixture folder -> converter, for the official fixtures this repository knows
FIXTURES = {
    "icg_mvsnet": "icg-official",
    "icg_mvsnet_trained": "icg-official",
    "mvster": "mvster-official",
    "geomvsnet": "geomvsnet-official",
}
PRESETS = ("icg_mvsnet", "mvster", "geomvsnet")


def _size(text: str) -> tuple[int, int]:
    h, w = text.lower().split("x")
    return int(h), int(w)


def parity(device: torch.device) -> bool:
    root = Path(os.environ.get("MVSKIT_REFERENCE_DIR", ROOT.parent / "shared" / "reference"))
    torch.backends.cudnn.allow_tf32 = False
    torch.backends.cuda.matmul.allow_tf32 = False
    ok = True
    print(f"1. parity on {device} (fixtures under {root})")
    for name, converter in FIXTURES.items():
        folder = root / name
        if not all((folder / f).is_file() for f in ("checkpoint.pth", "inputs.pt", "outputs.pt")):
            print(f"   {name}: not found, skipped")
            continue
        load = lambda f: torch.load(folder / f, map_location="cpu", weights_only=True)  # noqa: E731, B023
        inputs, outputs = load("inputs.pt"), load("outputs.pt")
        with tempfile.TemporaryDirectory() as tmp:
            ckpt, _ = convert_checkpoint(converter, folder / "checkpoint.pth", Path(tmp) / "n")
            net = mvskit.load_network(ckpt, map_location=device).eval()
        with torch.inference_mode():
            depth = net(batch_from_official(inputs).to(device)).depth.cpu()
        ref = outputs["depth"]
        equal = (depth == ref).float().mean().item()
        close = ((depth - ref).abs() <= 1e-3).float().mean().item()
        # near-ties of random-weight fixtures may flip; the trained one must agree
        good = close >= (0.999 if name.endswith("trained") else 0.98)
        ok = ok and good
        print(f"   {name}: final depth equal {equal:.2%}, within 1e-3 {close:.2%}", end="")
        print("" if good else "  <-- FAILED")
    return ok


def forward(
    device: torch.device, size: tuple[int, int], views: int, repeats: int, presets: list[str]
) -> None:
    print(f"\n2. forward at {size[0]}x{size[1]}, V={views}, on {device}")
    results = []
    for config in presets:
        for precision in ("fp32", "bf16"):
            spec = {
                "label": config,
                "threads": torch.get_num_threads(),
                "size": list(size),
                "views": views,
                "batch": 1,
                "warmup": 1,
                "repeats": repeats,
                "config": config,
                "device": str(device),
                "precision": precision,
            }
            results.append(run_isolated(spec))
    print(format_results(results))


def train_amp(device: torch.device, size: tuple[int, int], steps: int) -> None:
    # lazy: only this part needs the training package
    from benchmarks.bench_train import _batch
    from mvskit.training.run import build_loss
    from mvskit.training.trainer import Trainer

    print(f"\n3. {steps} AMP training steps of icg_mvsnet at {size[0]}x{size[1]}, V=5, B=2")
    cfg = mvskit.load_config("icg_mvsnet", ["train.batch_size=2", "train.amp=true"])
    torch.manual_seed(0)
    net = mvskit.CascadeMVSNet(cfg)
    trainer = Trainer(
        net,
        build_loss(cfg, net.num_stages),
        cfg.train,
        steps_per_epoch=10**6,
        total_steps=10**6,
        device=device,
    )
    batch = _batch(size, 5, 2)
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats()
    times, losses = [], []
    for _ in range(steps + 1):
        t0 = time.perf_counter()
        result = trainer.train_step(batch)
        if device.type == "cuda":
            torch.cuda.synchronize()
        times.append(time.perf_counter() - t0)
        losses.append(result.loss)
    peak = (
        f", CUDA peak {torch.cuda.max_memory_allocated() / 2**20:.0f} MiB"
        if device.type == "cuda"
        else ""
    )
    print(
        f"   amp={trainer.amp} ({cfg.train.amp_dtype}): median step "
        f"{statistics.median(times[1:]):.3f} s after one warm-up{peak}; "
        f"losses {', '.join(f'{v:.3f}' for v in losses)}"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--size", type=_size, default=(1152, 1600))
    parser.add_argument("--views", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--train-size", type=_size, default=(512, 640))
    parser.add_argument("--steps", type=int, default=5)
    parser.add_argument("--presets", nargs="+", default=list(PRESETS))
    args = parser.parse_args()
    device = torch.device(args.device)
    if device.type == "cuda":
        if not torch.cuda.is_available():
            print("no CUDA device here: pass --device cpu for a dry run", file=sys.stderr)
            return 2
        print(f"device: {torch.cuda.get_device_name(device)}, torch {torch.__version__}")
    ok = parity(device)
    forward(device, args.size, args.views, args.repeats, args.presets)
    train_amp(device, args.train_size, args.steps)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
