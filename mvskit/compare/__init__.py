"""Controlled module-swap comparisons: train, test, fuse, score and profile variants of one
config that differ by a few overrides, and report the differences as tables and plots.
"""

from mvskit.compare.data import ComparisonData
from mvskit.compare.report import markdown_table
from mvskit.compare.runner import ComparisonResult, RunResult, aggregate, run_comparison
from mvskit.compare.spec import BenchSpec, ComparisonSpec

__all__ = [
    "BenchSpec",
    "ComparisonData",
    "ComparisonResult",
    "ComparisonSpec",
    "RunResult",
    "aggregate",
    "markdown_table",
    "run_comparison",
]
