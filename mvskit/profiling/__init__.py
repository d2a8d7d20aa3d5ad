"""Profiling: forward-pass time, peak memory and parameters of assembled networks."""

from mvskit.profiling.forward import BenchResult, bench_batch, measure, run_isolated

__all__ = ["BenchResult", "bench_batch", "measure", "run_isolated"]
