"""The runs of a comparison: train, test, fuse and score one variant with one seed, and
many such runs at once.

Output folder (with :func:`~mvskit.compare.comparison.run_comparison`)::

    spec.yaml                       the comparison spec as run
    <variant>/seed<k>/run/          the training run (config.yaml, logs, model.ckpt)
    <variant>/seed<k>/test/         inference on the test scans (MVSNet output layout)
    <variant>/seed<k>/clouds/       fused point clouds (with a fuser)
    <variant>/seed<k>/result.json   every number of that run (per view, per scan)
    results.json                    every run's numbers, the settings and the statistics
    results.csv                     one row per variant (mean, std and interval over seeds)
    report.md                       summary, tables with intervals and verdicts, plots
    plots/*.png                     loss curves, means with intervals, paired differences

A finished ``<variant>/seed<k>/result.json`` is reused when the comparison is run again
into the same folder, so an interrupted comparison continues where it stopped; one made by
another resolved config of that run is refused, not reused. One of an older layout (without
per-view numbers) is evaluated again from its checkpoint, without training.

Variants and seeds are independent training runs: with ``jobs > 1`` they run in that many
worker processes at once (``spawn``), each with ``torch.get_num_threads() // jobs`` torch
threads (at least 1).
"""

from __future__ import annotations

import csv
import json
import multiprocessing
import statistics
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
from torch.utils.data import Dataset

from mvskit.compare.analysis import scan_summaries, view_summaries
from mvskit.compare.data import ComparisonData
from mvskit.compare.records import RESULT_FORMAT, RunResult, ScanRecord, ViewRecord
from mvskit.compare.spec import ComparisonSpec
from mvskit.data import collate
from mvskit.evaluation import depth_metrics_by_region, read_phenomenon_masks
from mvskit.evaluation.dtu import dtu_eval
from mvskit.fusion.build import build_fuser
from mvskit.fusion.run import fuse_to_ply
from mvskit.fusion.scene import MVSNetScene
from mvskit.inference import run_inference
from mvskit.io import read_pair, read_pfm, read_ply
from mvskit.kernel.config import ConfigError, config_differences, dump_config
from mvskit.kernel.documents import read_mapping
from mvskit.losses.targets import stage_stride
from mvskit.network import CascadeMVSNet
from mvskit.network.checkpoint import load_network, save_network
from mvskit.profiling.forward import run_isolated
from mvskit.training.checkpoints import RunPaths
from mvskit.training.run import train
from mvskit.training.state import seed_everything
from mvskit.utils.atomic import atomic_write_text

Log = Callable[[str], None]

#: The per-run metrics that come from training (kept when a run is evaluated again).
TRAINING_METRICS = ("train_seconds", "steps", "final_train_loss")


def _batches(dataset: Any) -> Any:
    for i in range(len(dataset)):
        yield collate([dataset[i]])


def _loss_curve(run_dir: Path) -> list[tuple[int, float]]:
    """``(step, loss)`` of every logged step, from the run's ``train_log.csv``."""
    path = RunPaths(run_dir).train_csv
    if not path.is_file():
        return []
    out = []
    with path.open(newline="", encoding="utf-8") as fh:
        for row in csv.DictReader(fh):
            try:
                out.append((int(row["step"]), float(row["loss"])))
            except (KeyError, TypeError, ValueError):
                continue
    return out


def _pairs(test_root: Path, scans: list[str]) -> dict[str, Any]:
    return {
        s: read_pair(test_root / s / "pair.txt")
        for s in scans
        if (test_root / s / "pair.txt").is_file()
    }


def _fit(mask: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """``mask`` resampled (nearest pixel centre) to ``shape``: phenomenon masks are at the
    stored ground truth's size, a dataset may resize it."""
    if mask.shape == shape:
        return mask
    h, w = mask.shape
    rows = np.minimum(((np.arange(shape[0]) + 0.5) * h / shape[0]).astype(np.int64), h - 1)
    cols = np.minimum(((np.arange(shape[1]) + 0.5) * w / shape[1]).astype(np.int64), w - 1)
    return mask[rows[:, None], cols[None, :]]


def view_metrics(data: ComparisonData, infer_dir: Path) -> list[ViewRecord]:
    """The depth metrics of every test view with ground truth, over all valid pixels and
    over each phenomenon region of its scan (``read_phenomenon_masks``), from the depth
    maps written under ``infer_dir`` (the same ground-truth sampling as the inference
    report: the ground truth at the depth map's stride)."""
    records: dict[tuple[str, int], ViewRecord] = {}
    for i in range(len(data.test)):
        sample = data.test[i]
        if sample.depth is None:
            continue
        scan = str(sample.meta.get("scan", "scan"))
        ids = sample.meta.get("view_ids")
        view = int(ids[0]) if ids is not None else i
        path = infer_dir / scan / "depth_est" / f"{view:08d}.pfm"
        pred = torch.from_numpy(np.ascontiguousarray(read_pfm(path)))
        H, W = (int(s) for s in sample.depth.shape)
        stride = stage_stride((H, W), (int(pred.shape[0]), int(pred.shape[1])))
        valid = sample.mask if sample.mask is not None else sample.depth > 0
        masks = {
            name: torch.from_numpy(np.ascontiguousarray(_fit(m, (H, W))[::stride, ::stride]))
            for name, m in read_phenomenon_masks(data.test_root / scan, view).items()
        }
        regions = depth_metrics_by_region(
            pred,
            sample.depth[::stride, ::stride].float(),
            valid[::stride, ::stride].bool(),
            masks,
        )
        if (scan, view) in records:
            raise ValueError(
                f"test view {view} of scan {scan!r} appears twice in the test set: the "
                f"paired statistics need each test view once"
            )
        records[(scan, view)] = ViewRecord(
            scan,
            view,
            {
                region: {k: float(v) for k, v in values.items() if k != "images"}
                for region, values in regions.items()
            },
        )
    return list(records.values())


def _score_clouds(
    fuser_spec: Any,
    infer_dir: Path,
    out_dir: Path,
    clouds: dict[str, Path],
    log: Log,
) -> list[ScanRecord]:
    """Fuses each test scan with ``fuser_spec`` (anything :func:`build_fuser` takes) and
    scores it against its ground-truth cloud (DTU protocol without observation masks:
    0.2-unit thinning, distances of 20 and more dropped)."""
    fuser = build_fuser(fuser_spec)
    out = []
    for scan, gt_path in clouds.items():
        folder = infer_dir / scan
        if not folder.is_dir():
            continue
        report = fuse_to_ply(fuser, MVSNetScene(folder), out_dir / f"{scan}.ply", progress=False)
        pred_xyz = read_ply(report.ply).xyz
        gt_xyz = read_ply(gt_path).xyz
        if len(pred_xyz) == 0:
            log(f"  {scan}: fusion kept no points")
            continue
        result = dtu_eval(pred_xyz, gt_xyz)
        out.append(
            ScanRecord(
                scan,
                {
                    "accuracy": float(result.accuracy),
                    "completeness": float(result.completeness),
                    "overall": float(result.overall),
                    "points": float(report.points),
                },
            )
        )
    return out


def untrained_label(variant: str) -> str:
    return f"{variant}_untrained"


def _evaluate(
    spec: ComparisonSpec,
    config: Any,
    checkpoint: Path,
    data: ComparisonData,
    folder: Path,
    label: str,
    seed: int,
    log: Log,
) -> tuple[dict[str, float], list[ViewRecord], list[ScanRecord]]:
    """Tests, fuses and scores one trained network."""
    net = load_network(checkpoint)
    metrics: dict[str, float] = {"parameters": float(sum(p.numel() for p in net.parameters()))}
    log(f"[{label} seed {seed}] testing on {len(data.test)} views")
    scans = sorted({str(data.test[i].meta.get("scan", "scan")) for i in range(len(data.test))})
    report = run_inference(
        net,
        _batches(data.test),
        folder / "test",
        device="cpu",
        pairs=_pairs(data.test_root, scans),
        previews=False,
        progress=False,
        total=len(data.test),
    )
    metrics["test_seconds_per_view"] = report.seconds / max(1, report.views)
    views = view_metrics(data, folder / "test")
    metrics.update(view_summaries(views))
    records: list[ScanRecord] = []
    fuser = spec.fuser if spec.fuser is not None else config.fusion
    if fuser is not None and data.clouds:
        log(f"[{label} seed {seed}] fusing and scoring {len(data.clouds)} point clouds")
        records = _score_clouds(fuser, folder / "test", folder / "clouds", data.clouds, log)
        metrics.update(scan_summaries(records))
    return metrics, views, records


def run_one(
    spec: ComparisonSpec,
    variant: str,
    seed: int,
    data: ComparisonData,
    out: Path,
    *,
    progress: bool,
    log: Log,
    untrained: bool = False,
) -> RunResult:
    """Trains (unless ``untrained``: the random initialisation of the same seed), tests,
    fuses and scores one variant; the result is stored and reused."""
    label = untrained_label(variant) if untrained else variant
    folder = out / label / f"seed{seed}"
    cached = folder / "result.json"
    config = spec.variant_config(variant, seed)
    resolved = dump_config(config)
    checkpoint = folder / "run" / "model.ckpt"
    if cached.is_file():
        try:
            stored = json_load(cached)
        except ConfigError:
            stored = None
            log(f"[{label} seed {seed}] {cached} is not readable: running it again")
        if stored is not None:
            changed = config_differences(stored.get("config", resolved), resolved)
            if changed:
                raise ConfigError(
                    f"{cached} was produced by another config of {label} (it differs in "
                    f"{', '.join(changed)}): run into another --out folder, or delete {folder}"
                )
            old = RunResult.from_dict(stored, str(cached))
            if stored.get("format") == RESULT_FORMAT:
                log(f"[{label} seed {seed}] reusing {cached}")
                return old
            if checkpoint.is_file():
                log(f"[{label} seed {seed}] {cached} has no per-view numbers: evaluating again")
                again, views, scans = _evaluate(
                    spec, config, checkpoint, data, folder, label, seed, log
                )
                kept = {k: old.metrics[k] for k in TRAINING_METRICS if k in old.metrics}
                result = RunResult(label, seed, {**again, **kept}, old.curve, views, scans)
                _store(cached, result, resolved)
                return result
    metrics: dict[str, float] = {}
    curve: list[tuple[int, float]] = []
    if untrained:
        seed_everything(seed)  # what a training run does before building the network
        checkpoint = save_network(
            CascadeMVSNet(config), checkpoint, meta={"untrained": True, "seed": seed}
        )
        metrics["steps"] = 0.0
    else:
        log(f"[{label} seed {seed}] training")
        start = time.perf_counter()
        trained = train(
            config,
            cast(Dataset, data.train),
            folder / "run",
            val_set=cast(Dataset, data.test),
            collate=collate,
            resume=True,
            device="cpu",
            progress=progress,
            log=lambda m: None,
        )
        metrics.update({"train_seconds": time.perf_counter() - start, "steps": float(trained.step)})
        curve = _loss_curve(folder / "run") or [(r.step, float(r.loss)) for r in trained.history]
        if curve:
            tail = [v for _, v in curve[-max(1, len(curve) // 10) :]]
            metrics["final_train_loss"] = float(statistics.fmean(tail))
        checkpoint = trained.checkpoint
    evaluated, views, scans = _evaluate(spec, config, checkpoint, data, folder, label, seed, log)
    result = RunResult(label, seed, {**metrics, **evaluated}, curve, views, scans)
    _store(cached, result, resolved)
    return result


def json_load(path: Path) -> dict[str, Any]:
    return read_mapping(path, "JSON document", "json")


def _store(path: Path, result: RunResult, resolved: dict[str, Any]) -> None:
    atomic_write_text(
        path, json.dumps({**result.to_dict(), "config": resolved}, indent=1, allow_nan=False)
    )


def profile(
    spec: ComparisonSpec, checkpoint: Path, size: tuple[int, int], views: int
) -> dict[str, float]:
    r = run_isolated(
        {
            "label": str(checkpoint),
            "checkpoint": str(checkpoint),
            "threads": spec.bench.threads,
            "size": list(size),
            "views": views,
            "batch": 1,
            "warmup": 1,
            "repeats": spec.bench.repeats,
        }
    )
    return {
        "forward_seconds": r.median_s,
        "forward_peak_mib": r.peak_rss_mib,
        "forward_mib": r.forward_mib,
    }


# ---------------------------------------------------------------- parallel runs

Task = tuple[str, int, bool]  # (variant, seed, untrained)

_WORKER_LOG: Any = None


def _init_worker(threads: int, queue: Any, start_method: str) -> None:
    global _WORKER_LOG
    torch.set_num_threads(threads)
    # a spawned process inherits "spawn" as its default start method; give the training's
    # data-loader workers the parent's (re-importing torch for each of them costs seconds)
    multiprocessing.set_start_method(start_method, force=True)
    _WORKER_LOG = queue


def _worker_log(message: str) -> None:
    _WORKER_LOG.put(message)


def _worker_run(spec: ComparisonSpec, data: ComparisonData, out: Path, task: Task) -> RunResult:
    variant, seed, untrained = task
    return run_one(
        spec, variant, seed, data, out, progress=False, log=_worker_log, untrained=untrained
    )


def threads_per_job(jobs: int, total: int | None = None) -> int:
    """Torch threads of each of ``jobs`` parallel runs: the process's threads split
    between them, at least one."""
    total = torch.get_num_threads() if total is None else total
    return max(1, total // max(1, jobs))


def run_all(
    spec: ComparisonSpec,
    data: ComparisonData,
    out: Path,
    tasks: list[Task],
    *,
    jobs: int = 1,
    threads: int | None = None,
    progress: bool = True,
    log: Log = print,
) -> list[RunResult]:
    """Runs ``tasks`` (in order, or ``jobs`` at a time in worker processes, each with
    ``threads`` torch threads, default :func:`threads_per_job`); the results are in the
    order of ``tasks`` either way."""
    if jobs < 1:
        raise ValueError(f"jobs must be at least 1, got {jobs}")
    if threads is not None and threads < 1:
        raise ValueError(f"threads must be at least 1, got {threads}")
    if jobs == 1 or len(tasks) <= 1:
        return [
            run_one(spec, v, seed, data, out, progress=progress, log=log, untrained=u)
            for v, seed, u in tasks
        ]
    workers = min(jobs, len(tasks))
    threads = threads or threads_per_job(jobs)
    log(f"running {len(tasks)} runs, {workers} at a time, {threads} torch thread(s) each")
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()

    def relay() -> None:
        while (message := queue.get()) is not None:
            log(message)

    reader = threading.Thread(target=relay, daemon=True)
    reader.start()
    try:
        with ProcessPoolExecutor(
            max_workers=workers,
            mp_context=ctx,
            initializer=_init_worker,
            initargs=(threads, queue, multiprocessing.get_start_method()),
        ) as pool:
            futures: list[Future[RunResult]] = [
                pool.submit(_worker_run, spec, data, out, task) for task in tasks
            ]
            try:
                return [f.result() for f in futures]
            except BaseException:
                for f in futures:
                    f.cancel()
                raise
    finally:
        queue.put(None)
        reader.join(timeout=10)
