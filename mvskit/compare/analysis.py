"""The statistics of a comparison, computed from its stored results alone.

For every variant and quantity (a metric, or a depth metric over a phenomenon region):
the mean over seeds with its Student-t interval; for every variant but the reference, the
paired difference over seeds and the paired bootstrap over test views (depth metrics) or
test scans (cloud metrics), each with its verdict. See :mod:`mvskit.compare.stats` for
the formulas and :mod:`mvskit.compare.metrics` for each metric's direction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mvskit.compare import metrics as M
from mvskit.compare.records import ALL, ComparisonResults, RunResult, ScanRecord, ViewRecord
from mvskit.compare.stats import (
    STREAMS,
    Interval,
    bootstrap_weights,
    paired_bootstrap,
    paired_t_interval,
    t_interval,
    verdict,
)


def view_summaries(views: list[ViewRecord]) -> dict[str, float]:
    """Per-seed depth summaries of a run's view records: ``test_<m>`` (and
    ``test_<m>@<region>``) is the mean of the per-view values over the views where the
    region has valid pixels (the official per-image averaging)."""
    sums: dict[str, list[float]] = {}
    for v in views:
        for region, numbers in v.regions.items():
            for name, value in numbers.items():
                if name in ("pixels", "images"):
                    continue
                sums.setdefault(M.quantity(M.depth_key(name), region), []).append(value)
    out = {}
    for q, values in sums.items():
        x = np.asarray(values, dtype=np.float64)
        x = x[np.isfinite(x)]
        out[q] = float(x.mean()) if x.size else math.nan
    return out


def scan_summaries(scans: list[ScanRecord]) -> dict[str, float]:
    """``cloud_<m>``: the mean over the fused scans of each cloud metric."""
    fields = sorted({k for s in scans for k in s.metrics})
    out = {}
    for name in fields:
        x = np.asarray([s.metrics.get(name, math.nan) for s in scans], dtype=np.float64)
        x = x[np.isfinite(x)]
        if x.size:
            out[f"cloud_{name}"] = float(x.mean())
    return out


@dataclass
class Difference:
    """A variant against the reference on one quantity."""

    interval: Interval
    verdict: str

    def to_dict(self) -> dict[str, Any]:
        return {**self.interval.to_dict(), "verdict": self.verdict}


@dataclass
class Analysis:
    """Every number of the report.

    Attributes:
        reference: the reference variant's name.
        variants: the rows in report order (those with runs).
        quantities: every quantity of any run, in the metric table's order.
        regions: ``"all"`` and the phenomenon regions met in the view records.
        values: ``(variant, quantity)`` -> ``{seed: value}``.
        summary: ``(variant, quantity)`` -> mean over seeds with its t interval.
        std: ``(variant, quantity)`` -> sample standard deviation over seeds (n >= 2).
        seeds: ``(variant, quantity)`` -> paired difference over seeds.
        bootstrap: ``(variant, quantity)`` -> paired bootstrap over test views / scans.
        units: ``"view"`` / ``"scan"`` -> the resampled units.
        region_pixels: region -> ``(share of the valid pixels, views with pixels)`` over
            the reference's first run.
    """

    reference: str
    variants: list[str]
    quantities: list[str]
    regions: list[str]
    confidence: float
    values: dict[tuple[str, str], dict[int, float]] = field(default_factory=dict)
    summary: dict[tuple[str, str], Interval] = field(default_factory=dict)
    std: dict[tuple[str, str], float] = field(default_factory=dict)
    seeds: dict[tuple[str, str], Difference] = field(default_factory=dict)
    bootstrap: dict[tuple[str, str], Difference] = field(default_factory=dict)
    units: dict[str, list[Any]] = field(default_factory=dict)
    region_pixels: dict[str, tuple[float, int]] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        def nested(table: dict[tuple[str, str], Any]) -> dict[str, dict[str, Any]]:
            out: dict[str, dict[str, Any]] = {}
            for (variant, q), value in table.items():
                out.setdefault(variant, {})[q] = (
                    value.to_dict() if hasattr(value, "to_dict") else value
                )
            return out

        return {
            "reference": self.reference,
            "confidence": self.confidence,
            "regions": self.regions,
            "summary": nested(self.summary),
            "paired_seeds": nested(self.seeds),
            "paired_bootstrap": nested(self.bootstrap),
            "bootstrap_units": {k: len(v) for k, v in self.units.items()},
        }

    def rows(self, results: ComparisonResults) -> list[dict[str, Any]]:
        """One row per variant: seeds, changes, and per quantity its mean, ``_std``
        and ``_ci_low`` / ``_ci_high`` where there are two seeds or more."""
        out = []
        for name in self.variants:
            info = results.variant(name)
            row: dict[str, Any] = {
                "variant": name,
                "seeds": len({r.seed for r in results.runs if r.variant == name}),
                "changes": info.changes,
            }
            for q in self.quantities:
                s = self.summary.get((name, q))
                if s is None or not math.isfinite(s.estimate):
                    continue
                row[q] = s.estimate
                if (name, q) in self.std:
                    row[f"{q}_std"] = self.std[(name, q)]
                if s.tested:
                    row[f"{q}_ci_low"] = s.low
                    row[f"{q}_ci_high"] = s.high
            out.append(row)
        return out


def _order(q: str) -> tuple[int, int, str]:
    key, region = M.split(q)
    keys = [m.key for m in M.METRICS]
    return (keys.index(key) if key in keys else len(keys), 0 if region == ALL else 1, q)


def _unit_values(run: RunResult, unit: str, q: str, units: list[Any]) -> np.ndarray:
    key, region = M.split(q)
    name = M.metric(key).field
    out = np.full(len(units), math.nan)
    index = {u: i for i, u in enumerate(units)}
    if unit == M.VIEW:
        for v in run.views:
            value = v.regions.get(region, {}).get(name)
            if value is not None and v.key in index:
                out[index[v.key]] = value
    else:
        for s in run.scans:
            if name in s.metrics and s.scan in index:
                out[index[s.scan]] = s.metrics[name]
    return out


def analyse(results: ComparisonResults) -> Analysis:
    """The statistics of ``results`` (see the module docstring)."""
    settings = results.statistics
    conf = settings.confidence
    by_variant: dict[str, dict[int, RunResult]] = {}
    for r in results.runs:
        by_variant.setdefault(r.variant, {})[r.seed] = r
    variants = [v.name for v in results.variants if v.name in by_variant]
    reference = results.reference
    quantities = sorted({q for r in results.runs for q in r.metrics}, key=_order)
    seen = {region for r in results.runs for v in r.views for region in v.regions}
    regions = [ALL, *sorted(seen - {ALL})] if seen else [ALL]
    analysis = Analysis(reference, variants, quantities, regions, conf)
    seed_order = {s: i for i, s in enumerate(results.seeds)}

    def seeds_of(runs: dict[int, RunResult]) -> list[int]:
        return sorted(runs, key=lambda s: (seed_order.get(s, len(seed_order)), s))

    for name in variants:
        runs = by_variant[name]
        for q in quantities:
            values = {s: runs[s].metrics[q] for s in seeds_of(runs) if q in runs[s].metrics}
            if not values:
                continue
            analysis.values[(name, q)] = values
            analysis.summary[(name, q)] = t_interval(list(values.values()), conf)
            finite = [v for v in values.values() if math.isfinite(v)]
            if len(finite) > 1:
                analysis.std[(name, q)] = float(np.std(finite, ddof=1))
    analysis.units = {
        M.VIEW: sorted({v.key for r in results.runs for v in r.views}),
        M.SCAN: sorted({s.scan for r in results.runs for s in r.scans}),
    }
    weights = {
        unit: bootstrap_weights(len(units), settings.resamples, settings.seed, STREAMS[unit])
        for unit, units in analysis.units.items()
        if units
    }
    ref_runs = by_variant.get(reference, {})
    for name in variants:
        if name == reference:
            continue
        runs = by_variant[name]
        common = [s for s in seeds_of(runs) if s in ref_runs]
        for q in quantities:
            m = M.metric(q)
            pairs = [
                (ref_runs[s].metrics[q], runs[s].metrics[q])
                for s in common
                if q in ref_runs[s].metrics and q in runs[s].metrics
            ]
            if not pairs:
                continue
            a, b = zip(*pairs)
            interval = paired_t_interval(a, b, conf)
            analysis.seeds[(name, q)] = Difference(interval, verdict(interval, m.better))
            unit = m.unit
            if unit is None or unit not in weights:
                continue
            units = analysis.units[unit]
            ref = np.stack([_unit_values(ref_runs[s], unit, q, units) for s in common])
            other = np.stack([_unit_values(runs[s], unit, q, units) for s in common])
            if not np.isfinite(other - ref).any():
                continue
            boot = paired_bootstrap(ref, other, weights[unit], conf)
            analysis.bootstrap[(name, q)] = Difference(boot, verdict(boot, m.better))
    first = next(iter(ref_runs.values()), None)
    if first is not None and first.views:
        total = sum(v.regions.get(ALL, {}).get("pixels", 0.0) for v in first.views)
        for region in regions:
            pixels = [v.regions.get(region, {}).get("pixels", 0.0) for v in first.views]
            pixels = [p for p in pixels if math.isfinite(p)]
            analysis.region_pixels[region] = (
                sum(pixels) / total if total else math.nan,
                sum(1 for p in pixels if p > 0),
            )
    return analysis
