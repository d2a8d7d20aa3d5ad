"""Intervals and verdicts of a comparison (NumPy and SciPy only).

- :func:`t_interval`: mean over seeds with its Student-t interval,
  ``mean ± t(1 - α/2, n - 1) · s / √n`` (``s`` the sample standard deviation, ``n - 1`` in
  its denominator; ``α = 1 - confidence``).
- :func:`paired_t_interval`: the same over the per-seed differences
  ``d_k = variant_k - reference_k`` of runs with the same seed (and so the same data order).
- :func:`bootstrap_weights`, :func:`paired_bootstrap`: a paired bootstrap over test units
  (views or scans): each resample draws ``U`` units with replacement, the same draw for both
  variants and every seed; its statistic is the mean over seeds and drawn units of the
  per-unit difference; the interval is the ``α/2`` and ``1 - α/2`` percentiles of the
  resampled statistics.
- :func:`verdict`: "better" / "worse" where the interval excludes 0 (in the metric's
  direction), "no detectable difference" where it does not, "not tested" without an
  interval (one seed, fewer than two units).

Non-finite values (a region without pixels in a view, a scan whose fusion kept nothing)
are left out; a pair counts only where both of its values are finite.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats as _scipy_stats

BETTER = "better"
WORSE = "worse"
NO_DIFFERENCE = "no detectable difference"
NOT_TESTED = "not tested"

#: The bootstrap's random streams: one per kind of unit, so that every metric over views
#: uses the same resampled views (and every cloud metric the same resampled scans).
STREAMS = {"view": 0, "scan": 1}


@dataclass(frozen=True)
class Interval:
    """An estimate and its interval.

    Attributes:
        estimate: the mean (of values, or of paired differences).
        low, high: the interval's bounds (NaN when not tested).
        n: the number of seeds (pairs) or units it is computed from.
        method: ``"t"`` or ``"bootstrap"``.
    """

    estimate: float
    low: float
    high: float
    n: int
    method: str

    @property
    def tested(self) -> bool:
        return math.isfinite(self.low) and math.isfinite(self.high)

    def excludes_zero(self) -> bool:
        return self.tested and (self.low > 0 or self.high < 0)

    def to_dict(self) -> dict[str, float | int | str | None]:
        def num(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        return {
            "estimate": num(self.estimate),
            "low": num(self.low),
            "high": num(self.high),
            "n": self.n,
            "method": self.method,
        }


def t_quantile(confidence: float, df: int) -> float:
    """The two-sided Student-t quantile ``t(1 - (1 - confidence) / 2, df)``."""
    if df < 1:
        raise ValueError(f"df must be at least 1, got {df}")
    return float(_scipy_stats.t.ppf(1 - (1 - confidence) / 2, df))


def _finite(values: Sequence[float] | np.ndarray) -> np.ndarray:
    x = np.asarray(values, dtype=np.float64).ravel()
    return x[np.isfinite(x)]


def t_interval(values: Sequence[float] | np.ndarray, confidence: float = 0.95) -> Interval:
    """Mean of the finite ``values`` with its Student-t interval (df = n - 1); one value
    gives the mean without an interval, none gives NaN."""
    x = _finite(values)
    n = int(x.size)
    if n == 0:
        return Interval(math.nan, math.nan, math.nan, 0, "t")
    mean = float(x.mean())
    if n == 1:
        return Interval(mean, math.nan, math.nan, 1, "t")
    half = t_quantile(confidence, n - 1) * float(x.std(ddof=1)) / math.sqrt(n)
    return Interval(mean, mean - half, mean + half, n, "t")


def paired_t_interval(
    reference: Sequence[float] | np.ndarray,
    other: Sequence[float] | np.ndarray,
    confidence: float = 0.95,
) -> Interval:
    """Mean of ``other - reference`` over the pairs where both are finite, with its
    Student-t interval (df = pairs - 1)."""
    a = np.asarray(reference, dtype=np.float64).ravel()
    b = np.asarray(other, dtype=np.float64).ravel()
    if a.shape != b.shape:
        raise ValueError(f"paired values differ in length: {a.size} and {b.size}")
    return t_interval(b - a, confidence)


def bootstrap_weights(units: int, resamples: int, seed: int, stream: int) -> np.ndarray:
    """:math:`(R, U)` how often each unit is drawn in each resample.

    Resample ``r`` draws ``units`` indices uniformly with replacement:
    ``numpy.random.default_rng(numpy.random.SeedSequence([seed, stream])).integers(0,
    units, size=(resamples, units))``, row ``r``.
    """
    if units < 1 or resamples < 1:
        raise ValueError(f"need at least one unit and one resample, got {units}, {resamples}")
    rng = np.random.default_rng(np.random.SeedSequence([seed, stream]))
    draws = rng.integers(0, units, size=(resamples, units))
    weights = np.zeros((resamples, units), dtype=np.float64)
    np.add.at(weights, (np.arange(resamples)[:, None], draws), 1.0)
    return weights


def paired_bootstrap(
    reference: np.ndarray,
    other: np.ndarray,
    weights: np.ndarray,
    confidence: float = 0.95,
) -> Interval:
    """Paired bootstrap of the mean difference ``other - reference``.

    Args:
        reference, other: :math:`(S, U)` per-seed, per-unit values of the two variants
            (the same units in the same order; NaN where a unit has no value).
        weights: :math:`(R, U)` from :func:`bootstrap_weights`.
        confidence: the interval's level.

    Returns:
        The mean difference over every finite (seed, unit) pair, and the percentile
        interval of the resampled means; not tested with fewer than two units that have a
        finite pair.
    """
    a = np.asarray(reference, dtype=np.float64)
    b = np.asarray(other, dtype=np.float64)
    if a.ndim != 2 or a.shape != b.shape:
        raise ValueError(
            f"expected two (seeds, units) arrays of one shape, got {a.shape} and {b.shape}"
        )
    if weights.ndim != 2 or weights.shape[1] != a.shape[1]:
        raise ValueError(f"weights {weights.shape} do not match {a.shape[1]} units")
    diff = b - a
    ok = np.isfinite(diff)
    total = np.where(ok, diff, 0.0).sum(axis=0)  # per unit, over seeds
    count = ok.sum(axis=0).astype(np.float64)
    units = int((count > 0).sum())
    if units == 0:
        return Interval(math.nan, math.nan, math.nan, 0, "bootstrap")
    estimate = float(total.sum() / count.sum())
    if units < 2:
        return Interval(estimate, math.nan, math.nan, units, "bootstrap")
    drawn = weights @ count
    with np.errstate(invalid="ignore", divide="ignore"):
        means = (weights @ total) / drawn
    means = means[drawn > 0]
    alpha = 1 - confidence
    low, high = np.quantile(means, [alpha / 2, 1 - alpha / 2])
    return Interval(estimate, float(low), float(high), units, "bootstrap")


def verdict(interval: Interval, better: str | None) -> str:
    """ "better" / "worse" where the interval of a difference excludes 0 (``better`` is
    ``"lower"`` or ``"higher"``), "no detectable difference" where it includes 0, "not
    tested" without an interval. A metric without a direction gets "" (not judged)."""
    if not interval.tested:
        return NOT_TESTED
    if better is None:
        return ""
    if better not in ("lower", "higher"):
        raise ValueError(f"direction must be 'lower', 'higher' or None, got {better!r}")
    if not interval.excludes_zero():
        return NO_DIFFERENCE
    lower = interval.high < 0
    return BETTER if lower == (better == "lower") else WORSE
