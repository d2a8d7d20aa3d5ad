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
- ``trainer-torch-bn`` (only when ``--rows`` names it): the trainer with torch's own
  BatchNorm kernel for every map (:data:`mvskit.nn.batchnorm.WIDE_VIEW` off during its
  steps), what the BatchNorm of the cost volumes on the wide view saves;
- ``trainer-torch-sample`` (only when named): the trainer with torch's own ``grid_sample``
  backward in the warps (:data:`mvskit.geometry.warping.SCATTER_BACKWARD` off during its
  steps), what the compiled scatter of the sampling gradient saves;
- ``trainer-torch-gates`` (only when named): the trainer with torch's operations for the
  pyramid's gated sums (:data:`mvskit_icg.ivf_fpn.COMPILED_GATES` off during its steps),
  what their compiled loops save;
- ``trainer-copied-taps`` (only when named): the trainer with the regularizers' depth taps
  on copies of the planes they read (:data:`mvskit.nn.layers.DEPTH_TAP_VIEWS` off during
  its steps), what convolving views of the planes saves;
- ``convolutions`` (only when named): the trainer's convolutions alone, every 2-D
  convolution and transposed convolution of one training forward of its network (the
  regularizers' 3-D convolutions are 2-D ones over planes), forward plus backward as many
  times as its step calls them, on tensors of their shapes and memory order made once
  (``benchmarks/bench_train_ops.py`` ``convolution_replay``). The reference step over this
  row is the most the trainer's samples/s could be the reference's if nothing but its
  convolutions took time; with ``trainer`` in the same run, the paired rounds also give
  what the rest of the trainer's step (its step less this row) would have to fall to
  for 1.5x;
- ``--checkpointing features,regularizers``: also ``trainer-ckpt``, the trainer with
  gradient checkpointing of those parts
  (:meth:`mvskit.network.CascadeMVSNet.set_gradient_checkpointing`);
- ``--end-to-end``: also ``mvskit.training.train`` on a rendered synthetic dataset of the
  same size, in its own process: the wall time between logged steps (data loading,
  logging and the progress bar included), from its CSV log; its ratio is to the
  reference step of the same thread count, and it is also printed against the same run's
  optimiser steps alone (the log's ``samples_per_s``), which saw the same load.

Prints samples/s (median step wall time) and each row's ratio to the reference step, and
the median process CPU time per step with the reference's CPU time over the row's (on
a loaded machine the CPU time follows the work done more closely than the wall time;
with several threads it adds the threads up); ``--memory``
adds each row's step peak: a fresh process per row builds only that row, takes one step
that is not counted (it loads the compiled loops and creates the optimiser's state) and
reports its peak resident memory over two more steps minus its resident memory before
them (weights, batch, optimiser state and code excluded), with the ratio to the
reference step's. On a shared machine
only ratios measured in the same run mean something.

After the table, each row's steps are paired with the reference step's of the same round
(the rows' steps of a round run one after the other, in alternating order): the
geometric mean of the per-round CPU-time ratios, with its 95 % Student-t interval on the
log scale, and ``no difference detectable`` where the interval holds 1; the optional
``trainer-*`` rows are also paired with ``trainer``. On a machine whose speed drifts
between minutes, the pairs cancel the drift that medians of whole rows keep.

``--profile`` also runs each row's step under ``torch.profiler`` in one more process
(two profiled steps per row, interleaved, averaged) and prints the forward and backward
seconds of each part (features, and per stage sampling, warping, aggregation,
regularisation, head; the loss, the optimiser) side by side with the reference step's,
and each row's costliest autograd nodes (:mod:`mvskit.profiling.step_breakdown`: a
part's backward is the time of the autograd nodes its forward's operators created). It
then prints each row's convolution kernels (forward and backward, all parts) against the
rest of its step, the reference step over a row's convolutions alone (the most the row's
samples/s could be the reference's if everything else took no time), what the rest
would have to fall to for 1.5x, and the costliest other operators side by side. The
profiler adds a fixed cost to every operator, so a step of more, smaller operators slows
down more under it: compare a part between rows with care, and take speed from the
timed rows.

``--huge-pages off on`` measures one block of rows per setting of torch's huge-page
allocations (:mod:`mvskit.utils.hugepages`; off by default, as the official scripts run;
``mvskit train`` runs with them on), each block's ratios to its own reference step, and
then mvskit's rows with huge pages against the reference step without (two processes, so
less robust to load than the interleaved rows of one block).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import statistics
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mvskit.profiling.isolated import run_json_worker
from mvskit.utils import hugepages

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


#: rows run only when named: the trainer with one of mvskit's own paths switched off,
#: ``row -> (module, switch)`` (a module-level flag, ``False`` during the row's steps)
SWITCHED_ROWS = {
    "trainer-torch-bn": ("mvskit.nn.batchnorm", "WIDE_VIEW"),
    "trainer-torch-sample": ("mvskit.geometry.warping", "SCATTER_BACKWARD"),
    "trainer-torch-gates": ("mvskit_icg.ivf_fpn", "COMPILED_GATES"),
    "trainer-copied-taps": ("mvskit.nn.layers", "DEPTH_TAP_VIEWS"),
}


def _switched_off(trainer: Any, batch: Any, module: Any, switch: str) -> Callable[[], None]:
    """A training step of ``trainer`` with ``module.switch`` off while it runs."""

    def step() -> None:
        setattr(module, switch, False)
        try:
            trainer.train_step(batch)
        finally:
            setattr(module, switch, True)

    return step


def _steps(spec: dict, only: str | None = None) -> dict:
    """The rows' step functions, all from the same initial weights (``only``: build just
    that row, for a memory measurement in a process of its own)."""
    import torch

    torch.set_num_threads(spec["threads"])
    from benchmarks.icg_reference import ReferenceTrainStep
    from mvskit import CascadeMVSNet, load_config
    from mvskit.training.run import build_loss
    from mvskit.training.trainer import Trainer

    cfg = load_config(spec["config"], [f"train.batch_size={spec['batch']}", *spec["overrides"]])
    batch = _batch(tuple(spec["size"]), spec["views"], spec["batch"])
    steps = {}
    if only in (None, "reference-step"):
        reference = ReferenceTrainStep(spec["config"], lr=cfg.train.scaled_lr())
        steps["reference-step"] = lambda: reference(batch)

    def fresh_trainer(checkpointing: tuple[str, ...] = ()) -> Trainer:
        # every trainer row starts from the same initial weights
        torch.manual_seed(0)
        net = CascadeMVSNet(cfg).set_gradient_checkpointing(checkpointing)
        loss = build_loss(cfg, net.num_stages)
        return Trainer(net, loss, cfg.train, steps_per_epoch=10**6, total_steps=10**6)

    if only in (None, "trainer", "plain-loop"):
        trainer = fresh_trainer()
        net, loss = trainer.network, trainer.loss
        opt, sched = trainer.optimizer, trainer.scheduler

        def plain() -> None:
            net.train()
            opt.zero_grad()
            out = net(batch)
            loss(out, batch).total.backward()
            opt.step()
            sched.step()

        if only in (None, "trainer"):
            steps["trainer"] = lambda: trainer.train_step(batch)
        if only in (None, "plain-loop"):
            steps["plain-loop"] = plain
    for row, (module, switch) in SWITCHED_ROWS.items():
        if row in (spec.get("rows") or []) and only in (None, row):
            steps[row] = _switched_off(
                fresh_trainer(), batch, importlib.import_module(module), switch
            )
    if "convolutions" in (spec.get("rows") or []) and only in (None, "convolutions"):
        # lazy: the recording needs the operator benchmark only for this row
        from benchmarks.bench_train_ops import convolution_replay, convolution_shapes

        micro, accumulation = cfg.train.micro_batches(1)
        shapes = convolution_shapes(
            spec["config"],
            tuple(spec["size"]),
            spec["views"],
            micro,
            [f"train.batch_size={spec['batch']}", *spec["overrides"]],
        )
        steps["convolutions"] = convolution_replay(
            Counter({key: calls * accumulation for key, calls in shapes.items()})
        )
    if spec.get("checkpointing") and only in (None, "trainer-ckpt"):
        ck = fresh_trainer(tuple(spec["checkpointing"]))
        steps["trainer-ckpt"] = lambda: ck.train_step(batch)
    return steps


def rows_of(spec: dict) -> list[str]:
    rows = ["reference-step", "trainer", "plain-loop"] + (
        ["trainer-ckpt"] if spec.get("checkpointing") else []
    )
    chosen = spec.get("rows") or rows
    named = [*rows, *SWITCHED_ROWS, "convolutions"]
    return [r for r in named if r in chosen or r == "reference-step"]


def worker(spec: dict) -> list[dict]:
    """All rows in one process, their steps interleaved (so each sees the same machine
    load), each timed separately."""
    import torch

    steps = {k: v for k, v in _steps(spec).items() if k in rows_of(spec)}
    for _ in range(spec["warmup"]):
        for step in steps.values():
            step()
    times: dict[str, list[float]] = {name: [] for name in steps}
    cpu: dict[str, list[float]] = {name: [] for name in steps}
    for i in range(spec["steps"]):
        order = list(steps) if i % 2 == 0 else list(reversed(steps))
        for name in order:
            t, c = time.perf_counter(), time.process_time()
            steps[name]()
            times[name].append(time.perf_counter() - t)
            cpu[name].append(time.process_time() - c)
    out = []
    for name, values in times.items():
        median = statistics.median(values)
        out.append(
            {
                "label": name,
                "threads": torch.get_num_threads(),
                "median_step_s": median,
                "median_cpu_s": statistics.median(cpu[name]),
                "samples_per_s": spec["batch"] / median,
                "cpu_steps": cpu[name],
            }
        )
    return out


def profile_rows(spec: dict) -> list[dict]:
    """Each row's step under ``torch.profiler``, all rows in one process: two profiled
    steps per row (each after a warm-up), the rows in turn and then in reverse order so
    that each sees the same machine load, and the mean of each row's two
    :class:`~mvskit.profiling.step_breakdown.StepBreakdown`."""
    from mvskit.profiling.step_breakdown import mean_breakdown, profile_step

    steps = {k: v for k, v in _steps(spec).items() if k in rows_of(spec)}
    profiled: dict[str, list] = {name: [] for name in steps}
    for order in (list(steps), list(reversed(steps))):
        for name in order:
            profiled[name].append(profile_step(steps[name]))
    return [
        {"label": name, "breakdown": mean_breakdown(runs).to_dict()}
        for name, runs in profiled.items()
    ]


def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def _reset_peak() -> bool:
    """Resets the process's peak resident memory (Linux ``clear_refs``); ``False`` where
    the kernel does not offer it (the peak then counts from the process's start)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def _peak_bytes() -> int:
    """The process's peak resident memory since the last :func:`_reset_peak`."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    # lazy: the runner imports torch, which the parent process of the rows does not need
    from mvskit.inference.runner import peak_rss_bytes

    return peak_rss_bytes()


def memory(spec: dict) -> dict:
    """Peak resident memory of one row's training step, in a process of its own: the
    peak over two steps minus the resident memory before them, both after one step
    that is not counted. That step loads what a process loads once (the compiled loops
    and their compiler, oneDNN's kernels) and creates the optimiser's state, so the
    figure is the step's own working memory: weights, batch, optimiser state and code
    excluded; the heap that step freed is returned to the system first. Where the peak
    cannot be reset, it counts from the process's start (``peak_reset`` false)."""
    # lazy: the runner imports torch, which the parent process of the rows does not need
    from mvskit.inference.runner import release_memory

    steps = _steps(spec, only=spec["row"])
    steps[spec["row"]]()
    release_memory()  # freed heap pages of that step back to the system
    before = _rss_bytes()
    reset = _reset_peak()
    for _ in range(2):
        steps[spec["row"]]()
    return {
        "label": spec["row"],
        "step_peak_bytes": _peak_bytes() - before,
        "peak_reset": reset,
    }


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
    # the same run's optimiser steps alone (the log's samples_per_s times train_step only)
    step_only = statistics.median(
        spec["batch"] / float(r["samples_per_s"]) for r in rows[spec["warmup"] :]
    )
    return {
        "label": spec["label"],
        "threads": torch.get_num_threads(),
        "median_step_s": median,
        "samples_per_s": spec["batch"] / median,
        "step_only_s": step_only,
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
    """One worker process; ``spec["huge_pages"]`` (``on``/``off``) sets torch's huge-page
    allocations there (:mod:`mvskit.utils.hugepages`)."""
    return run_json_worker(
        [__file__, "--worker", json.dumps(spec)],
        threads=spec["threads"],
        label=spec["label"],
        cwd=ROOT,
        env=hugepages.environment(spec.get("huge_pages") == "on"),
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
    parser.add_argument(
        "--memory", action="store_true", help="also each row's step peak RSS, one process each"
    )
    parser.add_argument(
        "--checkpointing",
        default="",
        help="also a trainer row with gradient checkpointing of these parts "
        "(comma-separated: features, regularizers)",
    )
    parser.add_argument(
        "--rows",
        default="",
        help="only these rows besides reference-step (comma-separated: trainer, plain-loop, "
        "trainer-ckpt, trainer-torch-bn, trainer-torch-sample, trainer-torch-gates, "
        "trainer-copied-taps, convolutions; the last five only when named)",
    )
    parser.add_argument(
        "--huge-pages",
        nargs="+",
        choices=["off", "on"],
        default=["off"],
        help="torch's huge-page CPU allocations in the worker processes, one block of rows "
        "per setting (default off, as the official scripts run; `mvskit train` runs with "
        "them on)",
    )
    parser.add_argument(
        "--profile",
        action="store_true",
        help="also each row's step under torch.profiler: forward and backward seconds per "
        "part, side by side with the reference step's (one more process)",
    )
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        spec = json.loads(args.worker)
        if spec["mode"] == "end-to-end":
            result = [end_to_end(spec)]
        elif spec["mode"] == "memory":
            result = [memory(spec)]
        elif spec["mode"] == "profile":
            result = profile_rows(spec)
        else:
            result = worker(spec)
        print(json.dumps(result))
        return 0
    h, w = (int(v) for v in args.size.split("x"))
    for threads in args.threads:
        blocks = {huge: _block(args, threads, huge, (h, w)) for huge in args.huge_pages}
        if "off" in blocks and "on" in blocks:
            official = blocks["off"][0]["samples_per_s"]  # the reference step, default pages
            for r in blocks["on"][1:]:
                if "median_cpu_s" in r:
                    print(
                        f"{r['label']} with huge pages against reference-step without "
                        f"(two processes): {r['samples_per_s'] / official:.2f}x samples/s"
                    )
    return 0


def paired_ratio(reference: list[float], row: list[float]) -> tuple[float, float, float]:
    """The geometric mean of ``reference[i] / row[i]`` over the rounds (a row's speed
    against the reference's, step by step) with its 95 % Student-t interval on the log
    scale: ``(estimate, low, high)``, NaN bounds with fewer than two rounds."""
    import math

    from mvskit.compare.stats import t_interval

    if len(reference) != len(row):
        raise ValueError(f"paired rounds differ in number: {len(reference)} and {len(row)}")
    logs = [math.log(a / b) for a, b in zip(reference, row, strict=True) if a > 0 and b > 0]
    iv = t_interval(logs)
    return math.exp(iv.estimate), math.exp(iv.low), math.exp(iv.high)


def paired_lines(rows: list[dict]) -> list[str]:
    """Each row's CPU time per step against the reference step's, round by round (the
    two steps of a round ran next to each other), and the optional ``trainer-*`` rows
    against ``trainer``: the ratio with its interval, and whether a difference is
    detectable at all."""
    steps = {r["label"]: r["cpu_steps"] for r in rows if r.get("cpu_steps")}
    if "reference-step" not in steps:
        return []
    pairs = [("reference-step", k) for k in steps if k != "reference-step"]
    if "trainer" in steps:
        pairs += [("trainer", k) for k in steps if k.startswith("trainer-")]
    lines = []
    for base, other in pairs:
        est, low, high = paired_ratio(steps[base], steps[other])
        n = len(steps[base])
        if low != low:  # NaN: one round
            lines.append(f"{other} against {base}, paired over {n} round: {est:.2f}x")
            continue
        verdict = (
            "no difference detectable"
            if low <= 1.0 <= high
            else ("faster" if low > 1.0 else "slower")
        )
        lines.append(
            f"{other} against {base}, paired over {n} rounds (cpu s of adjacent steps): "
            f"{est:.2f}x its samples/s, 95 % interval {low:.2f}-{high:.2f}x: {verdict}"
        )
    if {"trainer", "convolutions"} <= steps.keys():
        lines.append(rest_line(steps["reference-step"], steps["trainer"], steps["convolutions"]))
    return lines


def rest_line(reference: list[float], trainer: list[float], convolutions: list[float]) -> str:
    """What the trainer's step less its convolutions would have to fall to, as a share of
    its time now, for 1.5x the reference step's samples/s: per round
    ``(reference / 1.5 - convolutions) / (trainer - convolutions)``, the three steps of the
    round run next to each other, with the mean's 95 % Student-t interval over the
    rounds."""
    from mvskit.compare.stats import t_interval

    shares = [
        (r / 1.5 - c) / (t - c)
        for r, t, c in zip(reference, trainer, convolutions, strict=True)
        if t > c
    ]
    n = len(shares)
    if n == 0:
        return "the trainer's step took no longer than its convolutions alone in any round"
    iv = t_interval(shares)
    text = (
        f"for 1.5x reference-step's samples/s, the trainer's step less its convolutions "
        f"would have to fall to {100 * iv.estimate:.0f}% of its time now"
    )
    if iv.low != iv.low:  # NaN: one round
        return f"{text} (one round)"
    verdict = " (below zero: not reachable by the rest alone)" if iv.high < 0 else ""
    return (
        f"{text}, 95 % interval {100 * iv.low:.0f}% to {100 * iv.high:.0f}% over {n} rounds"
        f"{verdict}"
    )


def _block(args: argparse.Namespace, threads: int, huge: str, size: tuple[int, int]) -> list[dict]:
    """Measures and prints the rows at one thread count and huge-page setting; returns
    them, the reference step first."""
    h, w = size
    modes = ["steps"] + (["end-to-end"] if args.end_to_end else [])
    rows = []
    base = {
        "threads": threads,
        "size": [h, w],
        "views": args.views,
        "batch": args.batch,
        "steps": args.steps,
        "warmup": args.warmup,
        "config": args.config,
        "overrides": args.overrides,
        "checkpointing": args.checkpointing.split(",") if args.checkpointing else [],
        "rows": args.rows.split(",") if args.rows else [],
        "huge_pages": huge,
    }
    for mode in modes:
        rows.extend(run_isolated({**base, "label": mode, "mode": mode}))
    peaks: dict[str, float] = {}
    peaks_reset = True
    if args.memory:
        for row in rows_of(base):
            spec = {**base, "label": f"memory {row}", "mode": "memory", "row": row}
            measured = run_isolated(spec)[0]
            peaks[row] = measured["step_peak_bytes"]
            peaks_reset = peaks_reset and measured["peak_reset"]
    print(
        f"\n{args.config} training, {h}x{w}, V={args.views}, batch {args.batch}, "
        f"{threads} thread(s), huge pages {huge}, median of {args.steps} steps after "
        f"{args.warmup} warm-up"
    )
    width = max(15, *(len(r["label"]) for r in rows))
    header = (
        f"{'row':<{width}} {'threads':>7} {'step s':>8} {'samples/s':>10} {'/reference':>10} "
        f"{'cpu s':>8} {'/reference':>10}"
    )
    if peaks:
        header += f" {'peak MiB':>9} {'/reference':>10}"
    print(header)
    reference = rows[0]["samples_per_s"]
    reference_cpu = rows[0]["median_cpu_s"]
    for r in rows:
        rate = r["samples_per_s"]
        line = (
            f"{r['label']:<{width}} {r['threads']:>7} {r['median_step_s']:>8.3f} {rate:>10.3f} "
            f"{rate / reference:>10.2f}"
        )
        if "median_cpu_s" in r:
            line += f" {r['median_cpu_s']:>8.3f} {reference_cpu / r['median_cpu_s']:>10.2f}"
        else:
            line += f" {'':>8} {'':>10}"
        if r["label"] in peaks:
            peak = peaks[r["label"]]
            line += f" {peak / 2**20:>9.0f} {peak / peaks['reference-step']:>10.2f}"
        print(line)
    for line in paired_lines(rows):
        print(line)
    if peaks and not peaks_reset:
        print("peak MiB: this kernel cannot reset a process's peak; it counts from the start")
    if args.profile:
        # lazy: the formatting is needed only with --profile
        from mvskit.profiling.step_breakdown import (
            StepBreakdown,
            format_convolution_bound,
            format_step_breakdown,
            format_step_comparison,
        )

        profiled = {
            r["label"]: StepBreakdown.from_dict(r["breakdown"])
            for r in run_isolated({**base, "label": "profile", "mode": "profile"})
        }
        print()
        print(format_step_comparison(profiled, "reference-step"))
        print()
        print(format_convolution_bound(profiled, "reference-step"))
        for label, breakdown in profiled.items():
            if label != "reference-step":
                print(f"\n{label}:")
                print(format_step_breakdown(breakdown))
    by_label = {r["label"]: r for r in rows}
    if "end-to-end" in by_label:
        e2e = by_label["end-to-end"]
        print(
            f"end-to-end / step-only samples/s within the end-to-end run: "
            f"{e2e['step_only_s'] / e2e['median_step_s']:.2f} "
            f"(step alone {e2e['step_only_s']:.3f} s, with data loading and logging "
            f"{e2e['median_step_s']:.3f} s)"
        )
        if "trainer" in by_label:
            print(
                f"end-to-end / trainer row samples/s (another process): "
                f"{e2e['samples_per_s'] / by_label['trainer']['samples_per_s']:.2f}"
            )
    return rows


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    sys.exit(main())
