"""Controlled module-swap comparisons: train, test, fuse, score and profile variants of one
config that differ by a few overrides, and report the differences with their intervals and
verdicts (:mod:`mvskit.compare.stats`).
"""

from mvskit.compare.analysis import Analysis, analyse
from mvskit.compare.comparison import run_comparison
from mvskit.compare.data import ComparisonData
from mvskit.compare.records import ComparisonResult, ComparisonResults, RunResult
from mvskit.compare.report import markdown_table, rewrite_report, write_report
from mvskit.compare.spec import BenchSpec, ComparisonSpec, StatisticsSpec

__all__ = [
    "Analysis",
    "BenchSpec",
    "ComparisonData",
    "ComparisonResult",
    "ComparisonResults",
    "ComparisonSpec",
    "RunResult",
    "StatisticsSpec",
    "analyse",
    "markdown_table",
    "rewrite_report",
    "run_comparison",
    "write_report",
]
