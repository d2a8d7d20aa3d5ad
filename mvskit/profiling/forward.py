"""Forward-pass benchmarks: time, peak memory and parameters of an assembled network.

Every measurement runs in a fresh Python process, so its peak resident memory
(``ru_maxrss``) belongs to that network alone. Timing: ``warmup`` forwards, then the median
wall time (and process CPU time) of ``repeats`` forwards, eval mode, ``torch.inference_mode``,
random images with a rig of cameras orbiting a point (the geometry does not change the
work done). Results are meant to be compared within one run (same machine, same load).
"""

from __future__ import annotations

import importlib
import json
import os
import platform
import resource
import statistics
import sys
import time
from dataclasses import asdict, dataclass
from typing import Any

import torch

from mvskit.geometry.camera import invert_rigid
from mvskit.kernel.records import MVSBatch
from mvskit.network import CascadeMVSNet, build_network, load_network
from mvskit.profiling.breakdown import profile_forward
from mvskit.profiling.flops import CpuPeak, count_flops
from mvskit.profiling.isolated import run_json_worker
from mvskit.utils import hugepages


@dataclass
class BenchResult:
    """One measured configuration."""

    label: str
    threads: int
    size: tuple[int, int]
    views: int
    batch: int
    parameters: int
    times_s: list[float]
    cpu_times_s: list[float]
    rss_before_mib: float  # resident memory just before the first forward
    peak_rss_mib: float  # peak resident memory of the process (imports, model, forwards)
    rss_import_mib: float = 0.0  # resident memory after the imports, before the network
    precision: str = "fp32"
    device: str = "cpu"
    peak_cuda_mib: float | None = None  # CUDA allocator peak during the forwards
    breakdown: dict[str, Any] | None = None  # Breakdown.to_dict() with --profile
    huge_pages: bool = False  # torch's huge-page CPU allocations (mvskit.utils.hugepages)
    flops: int | None = None  # of one forward, with --flops (mvskit.profiling.flops)

    @property
    def median_s(self) -> float:
        return statistics.median(self.times_s)

    @property
    def median_cpu_s(self) -> float:
        return statistics.median(self.cpu_times_s)

    @property
    def forward_mib(self) -> float:
        return self.peak_rss_mib - self.rss_before_mib


def bench_batch(size: tuple[int, int], views: int, batch: int = 1, seed: int = 0) -> MVSBatch:
    """Random images and a DTU-like rig: focal 1.1 x width, sources on a 600-unit arc."""
    H, W = size
    gen = torch.Generator().manual_seed(seed)
    f = 1.1 * W
    K = torch.tensor([[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1]])
    poses = []
    for v in range(views):
        angle = torch.tensor(0.08 * ((v + 1) // 2) * (-1) ** v)
        c, s = torch.cos(angle), torch.sin(angle)
        ref_from_cam = torch.eye(4)
        ref_from_cam[:3, :3] = torch.tensor([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        target = torch.tensor([0.0, 0.0, 600.0])
        ref_from_cam[:3, 3] = target - ref_from_cam[:3, :3] @ target
        poses.append(invert_rigid(ref_from_cam))
    return MVSBatch(
        images=torch.rand(batch, views, 3, H, W, generator=gen),
        intrinsics=K.expand(batch, views, 3, 3).clone(),
        cam_from_world=torch.stack(poses).expand(batch, views, 4, 4).clone(),
        depth_range=torch.tensor([[425.0, 935.0]]).expand(batch, 2).clone(),
    )


def _rss_mib() -> float:
    """Peak resident memory of this process so far."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _current_rss_mib() -> float:
    try:
        with open("/proc/self/statm", encoding="ascii") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:  # not Linux: fall back to the peak so far
        return _rss_mib()


def measure(
    network: torch.nn.Module, batch: MVSBatch, *, label: str, warmup: int = 1, repeats: int = 3
) -> BenchResult:
    """Times ``network(batch)`` in this process (see :func:`run_isolated` for clean memory)."""
    network.eval()
    rss_before = _current_rss_mib()
    cuda = batch.images.device.type == "cuda"
    if cuda:
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats()
    times, cpu = [], []
    with torch.inference_mode():
        for i in range(warmup + repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            network(batch)
            if cuda:
                torch.cuda.synchronize()
            if i >= warmup:
                times.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
    return BenchResult(
        label=label,
        threads=torch.get_num_threads(),
        size=batch.image_size,
        views=batch.num_views,
        batch=batch.batch_size,
        parameters=sum(p.numel() for p in network.parameters()),
        times_s=times,
        cpu_times_s=cpu,
        rss_before_mib=rss_before,
        peak_rss_mib=_rss_mib(),
        precision=str(getattr(network, "precision", "fp32")),
        device=batch.images.device.type,
        peak_cuda_mib=torch.cuda.max_memory_allocated() / 2**20 if cuda else None,
    )


def run_isolated(spec: dict[str, Any]) -> BenchResult:
    """Runs one measurement in a fresh interpreter (``python -m mvskit.profiling.forward``);
    ``spec["env"]`` (optional) sets environment variables of that interpreter."""
    data = run_json_worker(
        ["-m", "mvskit.profiling.forward", json.dumps(spec)],
        threads=spec["threads"],
        label=str(spec.get("label")),
        pythonpath=spec.get("pythonpath", ()),
        env=spec.get("env"),
    )
    data["size"] = tuple(data["size"])
    return BenchResult(**data)


def _worker(spec: dict[str, Any]) -> BenchResult:
    torch.set_num_threads(int(spec["threads"]))
    rss_import = _current_rss_mib()
    if spec.get("builder"):
        module, _, func = spec["builder"].partition(":")
        network = getattr(importlib.import_module(module), func)(**spec.get("builder_args", {}))
    elif spec.get("checkpoint"):
        network = load_network(spec["checkpoint"])
    else:
        network = build_network(spec["config"], spec.get("overrides", []))
    device = torch.device(spec.get("device", "cpu"))
    precision = spec.get("precision", "fp32")
    if precision != "fp32":
        if not isinstance(network, CascadeMVSNet):
            raise ValueError(f"{spec['label']}: precision {precision} needs an mvskit network")
        network.set_precision(precision)
    network.to(device)
    batch = bench_batch(tuple(spec["size"]), spec["views"], spec.get("batch", 1)).to(device)
    result = measure(
        network,
        batch,
        label=spec["label"],
        warmup=spec.get("warmup", 1),
        repeats=spec.get("repeats", 3),
    )
    result.rss_import_mib = rss_import
    result.huge_pages = hugepages.enabled()
    if spec.get("profile"):
        result.breakdown = profile_forward(network, batch).to_dict()
    if spec.get("flops"):
        # after the timed forwards, whose time and peak memory it does not change
        result.flops = count_flops(network, batch)
    return result


def cpu_description() -> str:
    """The CPU model (Linux ``/proc/cpuinfo``, else :func:`platform.processor`) and the
    vector instruction set torch's CPU kernels use on it, and the kernel's transparent
    huge-page mode, e.g. ``AMD EPYC, torch CPU kernels AVX2, huge pages madvise``. bf16 is
    only fast where the CPU has bf16 instructions (AVX-512 BF16, AMX); elsewhere it is
    emulated and slower than float32. Huge-page allocations (:mod:`mvskit.utils.hugepages`)
    take effect where the mode is ``always`` or ``madvise``."""
    model = platform.processor() or "unknown CPU"
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    isa = torch.backends.cpu.get_cpu_capability()
    return f"{model}, torch CPU kernels {isa}, huge pages {hugepages.kernel_mode() or 'unknown'}"


def format_results(
    results: list[BenchResult], baseline: int | None = None, peak: CpuPeak | None = None
) -> str:
    """A table; with ``baseline`` (an index), ratios of time and memory to that row. Where
    rows counted their FLOPs (``--flops``): GFLOP per forward, the rate over the median
    time, and with ``peak`` (:func:`~mvskit.profiling.flops.nominal_peak`) that rate's
    share of the peak of the row's thread count."""
    head = ["network", "precision", "threads", "huge pages", "params", "median s", "cpu s"]
    head.append("import MiB")
    head += ["peak MiB", "forward MiB"]
    if any(r.peak_cuda_mib is not None for r in results):
        head.append("CUDA peak MiB")
    if baseline is not None:
        head += ["time ratio", "peak ratio"]
    counted = any(r.flops is not None for r in results)
    if counted:
        head += ["GFLOP", "GFLOP/s", "of peak"]
    rows = []
    for r in results:
        row = [
            r.label,
            r.precision,
            str(r.threads),
            "on" if r.huge_pages else "off",
            f"{r.parameters:,}",
            f"{r.median_s:.3f}",
            f"{r.median_cpu_s:.3f}",
            f"{r.rss_import_mib:.0f}",
            f"{r.peak_rss_mib:.0f}",
            f"{r.forward_mib:.0f}",
        ]
        if "CUDA peak MiB" in head:
            row.append("-" if r.peak_cuda_mib is None else f"{r.peak_cuda_mib:.0f}")
        if baseline is not None:
            b = results[baseline]
            row += [f"{r.median_s / b.median_s:.2f}", f"{r.peak_rss_mib / b.peak_rss_mib:.2f}"]
        if counted:
            row += _flop_cells(r, peak)
        rows.append(row)
    widths = [max(len(x) for x in col) for col in zip(head, *rows)]
    lines = [
        "  ".join(h.ljust(w) for h, w in zip(head, widths)),
        "  ".join("-" * w for w in widths),
    ]
    lines += ["  ".join(c.ljust(w) for c, w in zip(row, widths)) for row in rows]
    return "\n".join(lines)


def _flop_cells(r: BenchResult, peak: CpuPeak | None) -> list[str]:
    if r.flops is None:
        return ["-", "-", "-"]
    rate = r.flops / r.median_s / 1e9
    share = "-" if peak is None or r.device != "cpu" else f"{rate / (peak.gflops * r.threads):.0%}"
    return [f"{r.flops / 1e9:.1f}", f"{rate:.1f}", share]


if __name__ == "__main__":
    print(json.dumps(asdict(_worker(json.loads(sys.argv[1])))))
