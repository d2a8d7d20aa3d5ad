"""Training throughput: samples per second of mvskit's training step, side by side.

    .venv/bin/python benchmarks/bench_train.py --size 128x192 --views 5 --batch 2 --threads 1

Measurements run in fresh processes with the given thread count: build the network
from the config (``icg_mvsnet`` by default, its loss and ``train:`` recipe), warm up, then
time ``--steps`` optimiser steps on one fixed batch (random images, DTU-like rig, a
ground-truth plane). Rows, all starting from the same initial weights, their steps
interleaved in one process so that each sees the same machine load:

- ``reference-step``: the official ICG-MVSNet training step's op structure
  (``benchmarks/icg_reference.py`` ``ReferenceTrainStep``: per-view pyramids, a warp and
  correlation per source, 3-D convolutions with separate BatchNorm, the loss, backward,
  Adam), the row every ratio is taken against;
- ``trainer``: :class:`mvskit.training.trainer.Trainer` (the step ``mvskit train`` runs:
  micro-batches, loss, backward, Adam, schedule, global-batch bookkeeping);
- ``plain-loop``: mvskit's network, loss and optimiser in the bare loop of the official
  training scripts (zero_grad, forward, loss, backward, step, schedule step), to show what
  the trainer adds;
- ``--end-to-end``: also ``mvskit.training.train`` on a rendered synthetic dataset of the
  same size, in its own process: the wall time between logged steps (data loading,
  logging and the progress bar included), from its CSV log; its ratio is to the
  reference step of the same thread count.

Prints samples/s (median step), peak resident memory of the process, and each row's
ratio to the reference step. On a shared machine only ratios measured in the same run
mean something.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

from mvskit.profiling.isolated import run_json_worker

ROOT = Path(__file__).resolve().parents[1]


def _batch(size: tuple[int, int], views: int, batch: int):
    import torch

    from mvskit.profiling.forward import bench_batch

    b = bench_batch(size, views, batch)
    H, W = size
    gen = torch.Generator().manual_seed(1)
    b.depth = 600.0 + 50.0 * torch.rand(batch, H, W, generator=gen)
    b.mask = torch.ones(batch, H, W, dtype=torch.bool)
    return b


def worker(spec: dict) -> list[dict]:
    """Trainer and plain loop in one process, their steps interleaved (so both see the
    same machine load), each timed separately."""
    import torch

    torch.set_num_threads(spec["threads"])
    from benchmarks.icg_reference import ReferenceTrainStep
    from mvskit import CascadeMVSNet, load_config
    from mvskit.training.run import build_loss
    from mvskit.training.trainer import Trainer

    cfg = load_config(spec["config"], [f"train.batch_size={spec['batch']}", *spec["overrides"]])
    torch.manual_seed(0)
    net = CascadeMVSNet(cfg)
    loss = build_loss(cfg, net.num_stages)
    batch = _batch(tuple(spec["size"]), spec["views"], spec["batch"])
    trainer = Trainer(net, loss, cfg.train, steps_per_epoch=10**6, total_steps=10**6)
    opt, sched = trainer.optimizer, trainer.scheduler

    def plain() -> None:
        net.train()
        opt.zero_grad()
        out = net(batch)
        loss(out, batch).total.backward()
        opt.step()
        sched.step()

    reference = ReferenceTrainStep(spec["config"], lr=cfg.train.scaled_lr())
    steps = {
        "reference-step": lambda: reference(batch),
        "trainer": lambda: trainer.train_step(batch),
        "plain-loop": plain,
    }
    for _ in range(spec["warmup"]):
        for step in steps.values():
            step()
    times: dict[str, list[float]] = {name: [] for name in steps}
    for i in range(spec["steps"]):
        order = list(steps) if i % 2 == 0 else list(reversed(steps))
        for name in order:
            t = time.perf_counter()
            steps[name]()
            times[name].append(time.perf_counter() - t)
    out = []
    for name, values in times.items():
        median = statistics.median(values)
        out.append(
            {
                "label": name,
                "threads": torch.get_num_threads(),
                "median_step_s": median,
                "samples_per_s": spec["batch"] / median,
            }
        )
    return out


def end_to_end(spec: dict) -> dict:
    import csv

    import torch

    torch.set_num_threads(spec["threads"])
    from mvskit.cli import main
    from mvskit.data import build_dataset, collate
    from mvskit.training.run import train

    H, W = spec["size"]
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data"
        main(
            [
                "synth",
                str(data),
                "--scenes",
                "2",
                "--views",
                str(spec["views"]),
                "--size",
                f"{H}x{W}",
                "--lights",
                "1",
                "--quiet",
            ]
        )
        dataset = build_dataset("mvsnet", data / "mvs", num_views=spec["views"])
        steps = spec["warmup"] + spec["steps"]
        train(
            spec["config"],
            dataset,
            Path(tmp) / "run",
            collate=collate,
            progress=False,
            log=lambda _m: None,
            overrides=[
                f"train.batch_size={spec['batch']}",
                f"train.max_steps={steps}",
                "train.epochs=1000",
                "train.log_every=1",
                "train.num_workers=1",
                "train.checkpoint_every=0",
                *spec["overrides"],
            ],
        )
        with (Path(tmp) / "run" / "train_log.csv").open() as f:
            rows = list(csv.DictReader(f))
    median = statistics.median(wall_step_seconds(rows, spec["batch"])[spec["warmup"] :])
    return {
        "label": spec["label"],
        "threads": torch.get_num_threads(),
        "median_step_s": median,
        "samples_per_s": spec["batch"] / median,
    }


def wall_step_seconds(rows: list[dict], batch: int) -> list[float]:
    """Wall time between consecutive steps of a run logged at every step, from its CSV.

    ``samples_per_s`` times the optimiser step alone; ``epoch_samples_per_s`` is the
    epoch's samples over the time since the epoch's loader started, so its differences
    include reading the data, logging and the progress bar."""
    out: list[float] = []
    epoch, done, elapsed = None, 0, 0.0
    for row in rows:
        if row["epoch"] != epoch:
            epoch, done, elapsed = row["epoch"], 0, 0.0
        done += batch
        now = done / float(row["epoch_samples_per_s"])
        out.append(now - elapsed)
        elapsed = now
    return out


def run_isolated(spec: dict) -> list[dict]:
    return run_json_worker(
        [__file__, "--worker", json.dumps(spec)],
        threads=spec["threads"],
        label=spec["label"],
        cwd=ROOT,
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="128x192")
    parser.add_argument("--views", type=int, default=5)
    parser.add_argument("--batch", type=int, default=2)
    parser.add_argument("--threads", type=int, nargs="+", default=[1])
    parser.add_argument("--steps", type=int, default=5)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--config", default="icg_mvsnet")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--end-to-end", action="store_true")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        spec = json.loads(args.worker)
        result = [end_to_end(spec)] if spec["mode"] == "end-to-end" else worker(spec)
        print(json.dumps(result))
        return 0
    h, w = (int(v) for v in args.size.split("x"))
    modes = ["steps"] + (["end-to-end"] if args.end_to_end else [])
    for threads in args.threads:
        rows = []
        for mode in modes:
            spec = {
                "label": mode,
                "mode": mode,
                "threads": threads,
                "size": [h, w],
                "views": args.views,
                "batch": args.batch,
                "steps": args.steps,
                "warmup": args.warmup,
                "config": args.config,
                "overrides": args.overrides,
            }
            rows.extend(run_isolated(spec))
        print(
            f"\n{args.config} training, {h}x{w}, V={args.views}, batch {args.batch}, "
            f"{threads} thread(s), median of {args.steps} steps after {args.warmup} warm-up"
        )
        print(f"{'row':<15} {'threads':>7} {'step s':>8} {'samples/s':>10} {'/reference':>10}")
        reference = rows[0]["samples_per_s"]
        for r in rows:
            rate = r["samples_per_s"]
            print(
                f"{r['label']:<15} {r['threads']:>7} {r['median_step_s']:>8.3f} {rate:>10.3f} "
                f"{rate / reference:>10.2f}"
            )
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    sys.exit(main())
