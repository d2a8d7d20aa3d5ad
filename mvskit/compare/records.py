"""The records of a comparison: one run's numbers, and everything ``results.json`` holds.

A :class:`RunResult` is one variant trained with one seed, tested and scored: its per-seed
summaries (``metrics``), its training-loss curve, the depth metrics of every test view
(:class:`ViewRecord`, per phenomenon region where the scans have masks) and the cloud
metrics of every test scan (:class:`ScanRecord`). :class:`ComparisonResults` is the whole
comparison as stored in ``results.json``: the spec's settings, each variant's overrides and
resolved differences, the statistics settings, the environment and every run, so that the
report can be recomputed from the file alone (``mvskit compare --report-only DIR``).

Non-finite numbers are stored as ``null`` (JSON has no NaN) and read back as NaN.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from mvskit.kernel.config import ConfigError
from mvskit.kernel.documents import read_mapping

#: Version of the ``result.json`` / ``results.json`` layout; per-run files of an older
#: layout (no per-view records) are evaluated again from their checkpoint, not retrained.
RESULT_FORMAT = 2

#: The region of every valid pixel; phenomenon regions are named by their mask.
ALL = "all"


def number(value: Any) -> float | None:
    """A float for JSON: ``None`` for NaN and infinities."""
    value = float(value)
    return value if math.isfinite(value) else None


def read_number(value: Any, where: str) -> float:
    """The float stored by :func:`number` (``None`` is NaN); ``where`` names the field."""
    if value is None:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{where}: expected a number or null, got {value!r}")
    return float(value)


def _numbers(data: Any, where: str) -> dict[str, float]:
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping of numbers, got {type(data).__name__}")
    return {str(k): read_number(v, f"{where}.{k}") for k, v in data.items()}


def _field(data: Any, key: str, where: str) -> Any:
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping, got {type(data).__name__}")
    if key not in data:
        raise ConfigError(f"{where}: missing field {key!r}")
    return data[key]


@dataclass
class ViewRecord:
    """Depth metrics of one test view: ``regions[region][metric]`` (``ade``, ``tde_<X>``
    and ``pixels``, the number of valid pixels of the region; metrics NaN where 0)."""

    scan: str
    view: int
    regions: dict[str, dict[str, float]]

    @property
    def key(self) -> tuple[str, int]:
        return (self.scan, self.view)

    def to_dict(self) -> dict[str, Any]:
        return {
            "scan": self.scan,
            "view": self.view,
            "regions": {r: {k: number(v) for k, v in m.items()} for r, m in self.regions.items()},
        }

    @classmethod
    def from_dict(cls, data: Any, where: str) -> ViewRecord:
        regions = _field(data, "regions", where)
        if not isinstance(regions, dict):
            raise ConfigError(f"{where}.regions: expected a mapping of regions")
        return cls(
            str(_field(data, "scan", where)),
            int(_field(data, "view", where)),
            {str(r): _numbers(m, f"{where}.regions.{r}") for r, m in regions.items()},
        )


@dataclass
class ScanRecord:
    """Point-cloud metrics of one fused test scan (``accuracy``, ``completeness``,
    ``overall``, ``points``)."""

    scan: str
    metrics: dict[str, float]

    def to_dict(self) -> dict[str, Any]:
        return {"scan": self.scan, "metrics": {k: number(v) for k, v in self.metrics.items()}}

    @classmethod
    def from_dict(cls, data: Any, where: str) -> ScanRecord:
        return cls(
            str(_field(data, "scan", where)),
            _numbers(_field(data, "metrics", where), f"{where}.metrics"),
        )


@dataclass
class RunResult:
    """One variant trained with one seed, tested and scored.

    Attributes:
        variant: the variant's name (``<first>_untrained`` for the random initialisation).
        seed: ``train.seed``.
        metrics: per-seed summaries: ``parameters``, ``final_train_loss``, ``test_<m>``
            (mean over test views), ``test_<m>@<region>`` (the same over a phenomenon
            region), ``cloud_<m>`` (mean over test scans), ``forward_*``, ``train_seconds``.
        curve: ``(step, training loss)`` of every logged step.
        views: the depth metrics of every test view.
        scans: the cloud metrics of every fused test scan.
    """

    variant: str
    seed: int
    metrics: dict[str, float] = field(default_factory=dict)
    curve: list[tuple[int, float]] = field(default_factory=list)
    views: list[ViewRecord] = field(default_factory=list)
    scans: list[ScanRecord] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": RESULT_FORMAT,
            "variant": self.variant,
            "seed": self.seed,
            "metrics": {k: number(v) for k, v in self.metrics.items()},
            "curve": [[s, number(v)] for s, v in self.curve],
            "views": [v.to_dict() for v in self.views],
            "scans": [s.to_dict() for s in self.scans],
        }

    @classmethod
    def from_dict(cls, data: Any, where: str = "run") -> RunResult:
        curve = _field(data, "curve", where)
        if not isinstance(curve, list):
            raise ConfigError(f"{where}.curve: expected a list of [step, loss] pairs")
        try:
            points = [(int(s), read_number(v, f"{where}.curve")) for s, v in curve]
        except (TypeError, ValueError):
            raise ConfigError(f"{where}.curve: expected a list of [step, loss] pairs") from None
        views = data.get("views", [])
        scans = data.get("scans", [])
        if not isinstance(views, list) or not isinstance(scans, list):
            raise ConfigError(f"{where}: 'views' and 'scans' must be lists")
        return cls(
            str(_field(data, "variant", where)),
            int(_field(data, "seed", where)),
            _numbers(_field(data, "metrics", where), f"{where}.metrics"),
            points,
            [ViewRecord.from_dict(v, f"{where}.views[{i}]") for i, v in enumerate(views)],
            [ScanRecord.from_dict(s, f"{where}.scans[{i}]") for i, s in enumerate(scans)],
        )


@dataclass
class VariantInfo:
    """One row of the comparison: its overrides and the resolved settings that differ
    from the reference (the first variant)."""

    name: str
    overrides: list[str]
    differences: list[str] = field(default_factory=list)
    trained: bool = True

    @property
    def changes(self) -> str:
        if not self.trained:
            return "random initialisation, not trained"
        return "; ".join(self.overrides) or "(reference)"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Any, where: str) -> VariantInfo:
        overrides = _field(data, "overrides", where)
        differences = data.get("differences", [])
        if not isinstance(overrides, list) or not isinstance(differences, list):
            raise ConfigError(f"{where}: 'overrides' and 'differences' must be lists")
        return cls(
            str(_field(data, "name", where)),
            [str(o) for o in overrides],
            [str(d) for d in differences],
            bool(data.get("trained", True)),
        )


@dataclass
class StatisticsSettings:
    """How the report's intervals are computed (stored with the results).

    Attributes:
        confidence: the intervals' confidence level (0.95).
        resamples: number of paired-bootstrap resamples of the test views (scans).
        seed: seed of the bootstrap's random generator.
    """

    confidence: float = 0.95
    resamples: int = 2000
    seed: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {
            "confidence": self.confidence,
            "seed_interval": "student_t",
            "bootstrap": "paired, percentile",
            "resamples": self.resamples,
            "bootstrap_seed": self.seed,
        }

    @classmethod
    def from_dict(cls, data: Any, where: str) -> StatisticsSettings:
        confidence = read_number(_field(data, "confidence", where), f"{where}.confidence")
        if not 0.5 <= confidence < 1:
            raise ConfigError(f"{where}.confidence: expected a level in [0.5, 1), got {confidence}")
        resamples = _field(data, "resamples", where)
        seed = _field(data, "bootstrap_seed", where)
        if not isinstance(resamples, int) or resamples < 1:
            raise ConfigError(f"{where}.resamples: expected a positive integer, got {resamples!r}")
        if not isinstance(seed, int) or seed < 0:
            raise ConfigError(f"{where}.bootstrap_seed: expected an integer >= 0, got {seed!r}")
        return cls(confidence, resamples, seed)


@dataclass
class ComparisonResults:
    """Everything ``results.json`` holds (see the module docstring).

    ``variants`` lists every row in report order: the spec's variants (the first is the
    reference of every paired difference), then the untrained initialisation if tested.
    """

    name: str
    description: str
    base: str
    set: list[str]
    seeds: list[int]
    variants: list[VariantInfo]
    data: str
    statistics: StatisticsSettings
    runs: list[RunResult]
    environment: dict[str, Any] = field(default_factory=dict)
    configs: dict[str, Any] = field(default_factory=dict)

    @property
    def reference(self) -> str:
        return self.variants[0].name

    def variant(self, name: str) -> VariantInfo:
        for v in self.variants:
            if v.name == name:
                return v
        raise KeyError(name)

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": RESULT_FORMAT,
            "name": self.name,
            "description": self.description,
            "base": self.base,
            "set": list(self.set),
            "seeds": list(self.seeds),
            "reference": self.reference,
            "variants": [v.to_dict() for v in self.variants],
            "data": self.data,
            "statistics_settings": self.statistics.to_dict(),
            "environment": self.environment,
            "configs": self.configs,
            "runs": [r.to_dict() for r in self.runs],
        }

    @classmethod
    def from_dict(cls, data: Any, where: str = "results.json") -> ComparisonResults:
        fmt = _field(data, "format", where)
        if fmt != RESULT_FORMAT:
            raise ConfigError(
                f"{where}: format {fmt!r}, expected {RESULT_FORMAT} (made by another "
                f"version of mvskit: run the comparison again to rewrite it)"
            )
        variants = _field(data, "variants", where)
        runs = _field(data, "runs", where)
        seeds = _field(data, "seeds", where)
        if not isinstance(variants, list) or not variants:
            raise ConfigError(f"{where}.variants: expected a non-empty list")
        if not isinstance(runs, list):
            raise ConfigError(f"{where}.runs: expected a list")
        if not isinstance(seeds, list) or not all(isinstance(s, int) for s in seeds):
            raise ConfigError(f"{where}.seeds: expected a list of integers, got {seeds!r}")
        out = cls(
            name=str(_field(data, "name", where)),
            description=str(data.get("description", "")),
            base=str(_field(data, "base", where)),
            set=[str(o) for o in data.get("set", [])],
            seeds=list(seeds),
            variants=[
                VariantInfo.from_dict(v, f"{where}.variants[{i}]") for i, v in enumerate(variants)
            ],
            data=str(data.get("data", "")),
            statistics=StatisticsSettings.from_dict(
                _field(data, "statistics_settings", where), f"{where}.statistics_settings"
            ),
            runs=[RunResult.from_dict(r, f"{where}.runs[{i}]") for i, r in enumerate(runs)],
            environment=dict(data.get("environment", {})),
            configs=dict(data.get("configs", {})),
        )
        names = {v.name for v in out.variants}
        for i, r in enumerate(out.runs):
            if r.variant not in names:
                raise ConfigError(
                    f"{where}.runs[{i}].variant: {r.variant!r} is not one of the variants "
                    f"{sorted(names)}"
                )
        return out

    @classmethod
    def load(cls, path: str | Path) -> ComparisonResults:
        path = Path(path)
        return cls.from_dict(read_mapping(path, "comparison results", "json"), str(path))


@dataclass
class ComparisonResult:
    """What :func:`~mvskit.compare.run_comparison` returns: the stored results, one row
    of summaries per variant (``rows``) and the report's path."""

    results: ComparisonResults
    out: Path
    rows: list[dict[str, Any]]
    report: Path
    spec: Any = None

    @property
    def runs(self) -> list[RunResult]:
        return self.results.runs
