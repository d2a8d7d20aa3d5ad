"""Running a comparison: train, test, fuse, score and profile every variant.

Output folder::

    spec.yaml                       the comparison spec as run
    <variant>/seed<k>/run/          the training run (config.yaml, logs, model.ckpt)
    <variant>/seed<k>/test/         inference on the test scans (MVSNet output layout)
    <variant>/seed<k>/clouds/       fused point clouds (with a fuser)
    <variant>/seed<k>/result.json   every number of that run
    results.json, results.csv       one row per variant (mean over seeds)
    report.md                       the table, what each variant changes, the plots
    plots/*.png                     training loss curves and metric bars

A finished ``<variant>/seed<k>/result.json`` is reused when the comparison is run again
into the same folder (``resume``), so an interrupted comparison continues where it
stopped; one made by another resolved config of that run is refused, not reused.
"""

from __future__ import annotations

import json
import math
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
import yaml
from torch.utils.data import Dataset

from mvskit.compare.data import ComparisonData
from mvskit.compare.spec import ComparisonSpec
from mvskit.data import collate
from mvskit.kernel.config import ConfigError, config_differences, dump_config
from mvskit.network.checkpoint import load_network
from mvskit.profiling.forward import run_isolated
from mvskit.utils.atomic import atomic_write_text

Log = Callable[[str], None]


@dataclass
class RunResult:
    """One variant trained with one seed, tested and scored."""

    variant: str
    seed: int
    metrics: dict[str, float] = field(default_factory=dict)
    curve: list[tuple[int, float]] = field(default_factory=list)  # (step, training loss)

    def to_dict(self) -> dict[str, Any]:
        return {
            "variant": self.variant,
            "seed": self.seed,
            "metrics": self.metrics,
            "curve": [list(p) for p in self.curve],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunResult:
        return cls(
            data["variant"],
            int(data["seed"]),
            dict(data["metrics"]),
            [(int(s), float(v)) for s, v in data["curve"]],
        )


@dataclass
class ComparisonResult:
    spec: ComparisonSpec
    out: Path
    runs: list[RunResult]
    rows: list[dict[str, Any]]
    report: Path


def _batches(dataset: Any) -> Any:
    for i in range(len(dataset)):
        yield collate([dataset[i]])


def _loss_curve(run_dir: Path) -> list[tuple[int, float]]:
    """``(step, loss)`` of every logged step, from the run's ``train_log.csv``."""
    import csv

    from mvskit.training.checkpoints import RunPaths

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
    from mvskit.io import read_pair

    return {
        s: read_pair(test_root / s / "pair.txt")
        for s in scans
        if (test_root / s / "pair.txt").is_file()
    }


def _score_clouds(
    fuser_spec: Any,
    infer_dir: Path,
    out_dir: Path,
    clouds: dict[str, Path],
    log: Log,
) -> dict[str, float]:
    """Fuses each test scan with ``fuser_spec`` (anything :func:`build_fuser` takes) and
    scores it against its ground-truth cloud (DTU protocol without observation masks:
    0.2-unit thinning, distances of 20 and more dropped)."""
    from mvskit.evaluation.dtu import dtu_eval
    from mvskit.fusion.build import build_fuser
    from mvskit.fusion.run import fuse_to_ply
    from mvskit.fusion.scene import MVSNetScene
    from mvskit.io import read_ply

    fuser = build_fuser(fuser_spec)
    scores: dict[str, list[float]] = {
        "accuracy": [],
        "completeness": [],
        "overall": [],
        "points": [],
    }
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
        for key in ("accuracy", "completeness", "overall"):
            scores[key].append(getattr(result, key))
        scores["points"].append(float(report.points))
    return {f"cloud_{k}": float(np.mean(v)) for k, v in scores.items() if v}


def untrained_label(variant: str) -> str:
    return f"{variant}_untrained"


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
    from mvskit.inference import run_inference
    from mvskit.network import CascadeMVSNet
    from mvskit.network.checkpoint import save_network
    from mvskit.training.run import train
    from mvskit.training.state import seed_everything

    label = untrained_label(variant) if untrained else variant
    folder = out / label / f"seed{seed}"
    cached = folder / "result.json"
    config = spec.variant_config(variant, seed)
    resolved = dump_config(config)
    if cached.is_file():
        stored = json.loads(cached.read_text(encoding="utf-8"))
        changed = config_differences(stored.get("config", resolved), resolved)
        if changed:
            raise ConfigError(
                f"{cached} was produced by another config of {label} (it differs in "
                f"{', '.join(changed)}): run into another --out folder, or delete {folder}"
            )
        log(f"[{label} seed {seed}] reusing {cached}")
        return RunResult.from_dict(stored)
    metrics: dict[str, float] = {}
    curve: list[tuple[int, float]] = []
    if untrained:
        seed_everything(seed)  # what a training run does before building the network
        checkpoint = save_network(
            CascadeMVSNet(config),
            folder / "run" / "model.ckpt",
            meta={"untrained": True, "seed": seed},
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
    net = load_network(checkpoint)
    metrics["parameters"] = float(sum(p.numel() for p in net.parameters()))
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
    metrics.update({f"test_{k}": float(v) for k, v in report.metrics.items()})
    metrics["test_seconds_per_view"] = report.seconds / max(1, report.views)
    fuser = spec.fuser if spec.fuser is not None else config.fusion
    if fuser is not None and data.clouds:
        log(f"[{label} seed {seed}] fusing and scoring {len(data.clouds)} point clouds")
        metrics.update(_score_clouds(fuser, folder / "test", folder / "clouds", data.clouds, log))
    result = RunResult(label, seed, metrics, curve)
    atomic_write_text(cached, json.dumps({**result.to_dict(), "config": resolved}, indent=2))
    return result


def _profile(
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


def aggregate(spec: ComparisonSpec, runs: list[RunResult]) -> list[dict[str, Any]]:
    """One row per variant: mean (and standard deviation over seeds) of every metric."""
    rows = []
    first = next(iter(spec.variants))
    labels = {v: "; ".join(o) or "(reference)" for v, o in spec.variants.items()}
    if spec.untrained:
        labels[untrained_label(first)] = "random initialisation, not trained"
    for variant, changes in labels.items():
        mine = [r for r in runs if r.variant == variant]
        if not mine:
            continue
        keys = sorted({k for r in mine for k in r.metrics})
        row: dict[str, Any] = {"variant": variant, "seeds": len(mine), "changes": changes}
        for key in keys:
            values = [
                r.metrics[key] for r in mine if key in r.metrics and not math.isnan(r.metrics[key])
            ]
            if not values:
                continue
            row[key] = statistics.fmean(values)
            if len(values) > 1:
                row[f"{key}_std"] = statistics.stdev(values)
        rows.append(row)
    return rows


def run_comparison(
    spec: ComparisonSpec,
    data: ComparisonData,
    out: str | Path,
    *,
    progress: bool = True,
    log: Log = print,
) -> ComparisonResult:
    """Runs every variant and seed of ``spec`` on ``data`` and writes the report."""
    from mvskit.compare.report import write_report

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for variant in spec.variants:  # fail fast: every config resolves before any training
        spec.variant_config(variant, spec.seeds[0])
    if spec.fuser is not None:
        from mvskit.fusion.build import build_fuser

        build_fuser(spec.fuser)
    atomic_write_text(
        out / "spec.yaml", yaml.safe_dump(spec.model_dump(mode="json"), sort_keys=False)
    )
    runs = [
        run_one(spec, v, seed, data, out, progress=progress, log=log)
        for v in spec.variants
        for seed in spec.seeds
    ]
    if spec.untrained:
        first = next(iter(spec.variants))
        runs += [
            run_one(spec, first, seed, data, out, progress=progress, log=log, untrained=True)
            for seed in spec.seeds
        ]
    if spec.bench.enabled and len(data.test):
        sample = data.test[0]
        size = spec.bench.size or (int(sample.images.shape[-2]), int(sample.images.shape[-1]))
        views = spec.bench.views or int(sample.images.shape[0])
        for variant in spec.variants:
            ckpt = out / variant / f"seed{spec.seeds[0]}" / "run" / "model.ckpt"
            log(f"[{variant}] forward benchmark at {size[0]}x{size[1]}, V={views}")
            prof = _profile(spec, ckpt, size, views)
            for r in runs:  # measured on the first seed's network only
                if r.variant == variant and r.seed == spec.seeds[0]:
                    r.metrics.update(prof)
    rows = aggregate(spec, runs)
    report = write_report(spec, data, runs, rows, out)
    return ComparisonResult(spec, out, runs, rows, report)
