"""A whole comparison: every run (:mod:`mvskit.compare.runner`), the forward benchmark,
the stored results and the report (:mod:`mvskit.compare.report`)."""

from __future__ import annotations

import platform
from pathlib import Path
from typing import Any

import numpy as np
import scipy
import torch
import yaml

import mvskit
from mvskit.compare.analysis import analyse
from mvskit.compare.data import ComparisonData
from mvskit.compare.records import (
    ComparisonResult,
    ComparisonResults,
    RunResult,
    StatisticsSettings,
    VariantInfo,
)
from mvskit.compare.report import write_report
from mvskit.compare.runner import Log, Task, profile, run_all, threads_per_job, untrained_label
from mvskit.compare.spec import ComparisonSpec
from mvskit.fusion.build import build_fuser
from mvskit.kernel.config import dump_config
from mvskit.utils.atomic import atomic_write_text


def environment(jobs: int, threads: int | None = None) -> dict[str, Any]:
    """Library versions and thread settings, recorded with the results."""
    return {
        "mvskit": getattr(mvskit, "__version__", "unknown"),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "platform": platform.platform(),
        "jobs": jobs,
        "torch_threads_per_run": (threads or threads_per_job(jobs))
        if jobs > 1
        else torch.get_num_threads(),
    }


def comparison_results(
    spec: ComparisonSpec,
    data: ComparisonData,
    runs: list[RunResult],
    *,
    jobs: int = 1,
    threads: int | None = None,
) -> ComparisonResults:
    """The record of a comparison that ``results.json`` stores."""
    first = next(iter(spec.variants))
    variants = [
        VariantInfo(name, list(overrides), spec.differences(name))
        for name, overrides in spec.variants.items()
    ]
    if spec.untrained:
        variants.append(VariantInfo(untrained_label(first), [], [], trained=False))
    return ComparisonResults(
        name=spec.name,
        description=spec.description,
        base=spec.base,
        set=list(spec.set),
        seeds=list(spec.seeds),
        variants=variants,
        data=data.description,
        statistics=StatisticsSettings(
            spec.statistics.confidence, spec.statistics.resamples, spec.statistics.seed
        ),
        runs=runs,
        environment=environment(jobs, threads),
        configs={
            name: dump_config(spec.variant_config(name, spec.seeds[0])) for name in spec.variants
        },
    )


def run_comparison(
    spec: ComparisonSpec,
    data: ComparisonData,
    out: str | Path,
    *,
    jobs: int = 1,
    threads: int | None = None,
    progress: bool = True,
    log: Log = print,
) -> ComparisonResult:
    """Runs every variant and seed of ``spec`` on ``data`` and writes the report.

    Args:
        jobs: training runs at once, each in its own worker process (1: in this process).
        threads: torch threads of each worker (default: this process's torch threads
            divided by ``jobs``, at least 1); with ``jobs=1`` the runs use this process's.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for variant in spec.variants:  # fail fast: every config resolves before any training
        spec.variant_config(variant, spec.seeds[0])
    if spec.fuser is not None:
        build_fuser(spec.fuser)
    atomic_write_text(
        out / "spec.yaml", yaml.safe_dump(spec.model_dump(mode="json"), sort_keys=False)
    )
    tasks: list[Task] = [(v, seed, False) for v in spec.variants for seed in spec.seeds]
    if spec.untrained:
        first = next(iter(spec.variants))
        tasks += [(first, seed, True) for seed in spec.seeds]
    runs = run_all(spec, data, out, tasks, jobs=jobs, threads=threads, progress=progress, log=log)
    if spec.bench.enabled and len(data.test):
        sample = data.test[0]
        size = spec.bench.size or (int(sample.images.shape[-2]), int(sample.images.shape[-1]))
        views = spec.bench.views or int(sample.images.shape[0])
        for variant in spec.variants:
            ckpt = out / variant / f"seed{spec.seeds[0]}" / "run" / "model.ckpt"
            log(f"[{variant}] forward benchmark at {size[0]}x{size[1]}, V={views}")
            prof = profile(spec, ckpt, size, views)
            for r in runs:  # measured on the first seed's network only
                if r.variant == variant and r.seed == spec.seeds[0]:
                    r.metrics.update(prof)
    results = comparison_results(spec, data, runs, jobs=jobs, threads=threads)
    analysis = analyse(results)
    report = write_report(results, out, analysis=analysis)
    return ComparisonResult(results, out, analysis.rows(results), report, spec)
