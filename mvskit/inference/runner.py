"""Running a trained network over samples and writing its depth maps.

:func:`run_inference` feeds batches to the network in eval mode under
``torch.inference_mode`` (any image size: the network pads to its size multiple and crops
back), writes each reference view with :class:`~mvskit.inference.writer.MVSNetWriter`,
and reports time, peak memory and, where the samples carry ground truth, depth errors.

Peak memory: on CPU the peak resident set size of the process (``ru_maxrss``, which
includes loading the model and data); on CUDA also the peak memory allocated by torch on
the device during the run. On CPU, freed heap memory is handed back to the system after
every batch, so the peak is that of one forward pass, not of the fragments of several.
"""

from __future__ import annotations

import ctypes
import resource
import sys
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from tqdm import tqdm

from mvskit.data.workers import unwrap_failures
from mvskit.evaluation import DEFAULT_THRESHOLDS, DepthMetricsMeter
from mvskit.geometry.camera import scale_intrinsics
from mvskit.inference.writer import MVSNetWriter, ViewResult, image_for_output
from mvskit.io import ViewPair
from mvskit.kernel.records import MVSBatch, MVSOutput
from mvskit.losses.targets import stage_stride
from mvskit.network import CascadeMVSNet
from mvskit.training.batching import prepare_batch


@dataclass
class InferenceReport:
    """What :func:`run_inference` did.

    Attributes:
        out: the output folder.
        views: reference views written.
        scans: scan names, in the order met.
        seconds: wall time of the loop.
        peak_rss_bytes: peak resident memory of the process.
        peak_cuda_bytes: peak memory allocated on the CUDA device (``None`` on CPU).
        metrics: depth errors over the views with ground truth (empty without).
    """

    out: Path
    views: int
    scans: list[str]
    seconds: float
    peak_rss_bytes: int
    peak_cuda_bytes: int | None = None
    metrics: dict[str, float] = field(default_factory=dict)


def peak_rss_bytes() -> int:
    """Peak resident set size of this process so far."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(peak if sys.platform == "darwin" else peak * 1024)


def release_memory() -> None:
    """Returns freed heap memory to the system (glibc ``malloc_trim``), so that the peak
    of one view's forward pass does not stack on the fragments of the previous one."""
    global _TRIM
    if _TRIM is None:
        try:
            _TRIM = ctypes.CDLL("libc.so.6").malloc_trim
        except (OSError, AttributeError):
            _TRIM = False
    if _TRIM:
        _TRIM(0)


_TRIM: Any = None


def final_confidence(output: MVSOutput, mode: str) -> torch.Tensor:
    """:math:`(B, h, w)` confidence at the final depth map's pixels.

    ``last``: the final stage's (what DTU fusion thresholds); ``product``: the product of
    every stage's confidence, each upsampled bilinearly (``align_corners=True``) to the
    final resolution (the Tanks and Temples variant).
    """
    size = tuple(output.depth.shape[-2:])

    def at_final(conf: torch.Tensor) -> torch.Tensor:
        if tuple(conf.shape[-2:]) == size:
            return conf
        return F.interpolate(
            conf.unsqueeze(1), size=list(size), mode="bilinear", align_corners=True
        ).squeeze(1)

    if mode == "last":
        return at_final(output.confidence)
    if mode == "product":
        conf = torch.ones_like(output.depth)
        for stage in output.stages:
            conf = conf * at_final(stage.confidence)
        return conf
    raise ValueError(f"confidence mode must be 'last' or 'product', got {mode!r}")


def _meta(batch: MVSBatch, key: str, i: int, default):
    value = batch.meta.get(key)
    if isinstance(value, list | tuple) and len(value) == batch.batch_size:
        value = value[i]
    return default if value is None else value


def view_results(
    batch: MVSBatch, output: MVSOutput, confidence: str = "last", counter: int = 0
) -> list[ViewResult]:
    """The per-sample :class:`ViewResult` objects of one batch."""
    depth = output.depth.float()
    conf = final_confidence(output, confidence).float()
    stride = stage_stride(batch.image_size, (int(depth.shape[-2]), int(depth.shape[-1])))
    K = scale_intrinsics(batch.intrinsics[:, 0].float(), 1.0 / stride)
    results = []
    for i in range(batch.batch_size):
        views = _meta(batch, "view_ids", i, None)
        view = int(views[0]) if views is not None else counter + i
        sources = [int(v) for v in views[1:]] if views is not None else []
        gt = mask = None
        if batch.depth is not None:
            gt = batch.depth[i, ::stride, ::stride].float().cpu().numpy()
            m = batch.mask[i] if batch.mask is not None else batch.depth[i] > 0
            mask = m[::stride, ::stride].bool().cpu().numpy()
        results.append(
            ViewResult(
                scan=str(_meta(batch, "scan", i, "scan")),
                view=view,
                sources=sources,
                depth=depth[i].cpu().numpy(),
                confidence=conf[i].cpu().numpy(),
                image=image_for_output(batch.images[i, 0].float().cpu().numpy(), stride),
                K=K[i].cpu().numpy(),
                cam_from_world=batch.cam_from_world[i, 0].float().cpu().numpy(),
                depth_range=tuple(float(v) for v in batch.depth_range[i]),  # type: ignore[arg-type]
                gt_depth=gt,
                gt_mask=mask,
            )
        )
    return results


@torch.inference_mode()
def run_inference(
    network: CascadeMVSNet,
    batches: Iterable[MVSBatch],
    out: str | Path,
    *,
    device: torch.device | str = "cpu",
    pairs: Mapping[str, list[ViewPair]] | None = None,
    confidence: str = "last",
    previews: bool = True,
    progress: bool = True,
    total: int | None = None,
    thresholds: tuple[float, ...] = DEFAULT_THRESHOLDS,
) -> InferenceReport:
    """Writes every sample's depth and confidence under ``out``.

    Args:
        batches: the samples (``meta`` ``scan`` and ``view_ids`` name the files; without
            them the scan is ``scan`` and views are numbered in order).
        pairs: each scan's full ``pair.txt`` entries to copy into the output (default:
            each written view with the sources it used).
        confidence: ``last`` or ``product`` (see :func:`final_confidence`).
        previews: also write the PNG previews and contact sheets.
        total: number of views, for the progress bar.
    """
    device = torch.device(device)
    network = network.to(device).eval()
    writer = MVSNetWriter(Path(out), previews=previews)
    meter = DepthMetricsMeter(thresholds)
    used: dict[str, list[tuple[int, list[int]]]] = {}
    count = 0
    with_gt = False
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    start = time.perf_counter()
    bar = tqdm(total=total, desc="infer", unit="view", disable=not progress, file=sys.stderr)
    with writer.session():
        try:
            for batch in unwrap_failures(batches):
                batch = prepare_batch(batch, device)
                output = network(batch)
                for r in view_results(batch, output, confidence, counter=count):
                    if used and r.scan not in used:  # batches come scan by scan
                        last = next(reversed(used))
                        writer.finish_scan(last, _scan_pairs(pairs, last, used[last]))
                    writer.write(r)
                    used.setdefault(r.scan, []).append((r.view, r.sources))
                    if r.gt_depth is not None and r.gt_mask is not None:
                        with_gt = True
                        meter.update(
                            torch.from_numpy(r.depth),
                            torch.from_numpy(r.gt_depth),
                            torch.from_numpy(r.gt_mask),
                        )
                    count += 1
                del output
                if device.type == "cpu":
                    release_memory()
                bar.set_postfix(
                    views=count, rss=f"{peak_rss_bytes() / 2**30:.2f}GiB", refresh=False
                )
                bar.update(batch.batch_size)
        finally:
            bar.close()
        seconds = time.perf_counter() - start
        if used:
            last = next(reversed(used))
            writer.finish_scan(last, _scan_pairs(pairs, last, used[last]))
    metrics = meter.compute() if with_gt else {}
    return InferenceReport(
        out=Path(out),
        views=count,
        scans=list(used),
        seconds=seconds,
        peak_rss_bytes=peak_rss_bytes(),
        peak_cuda_bytes=int(torch.cuda.max_memory_allocated(device))
        if device.type == "cuda"
        else None,
        metrics=metrics,
    )


def _scan_pairs(
    pairs: Mapping[str, list[ViewPair]] | None, scan: str, used: list[tuple[int, list[int]]]
) -> list[ViewPair] | list[tuple[int, list[int]]]:
    known = (pairs or {}).get(scan)
    return list(known) if known else _unique(used)


def _unique(entries: list[tuple[int, list[int]]]) -> list[tuple[int, list[int]]]:
    seen: dict[int, list[int]] = {}
    for view, sources in entries:
        seen.setdefault(view, sources)
    return sorted(seen.items())


__all__ = ["InferenceReport", "final_confidence", "peak_rss_bytes", "run_inference", "view_results"]
