"""The metrics of a comparison in one table: title, format, direction and what the
paired bootstrap resamples.

A quantity of the report is a metric key (``test_ade``) or, for a depth metric over a
phenomenon region, ``<key>@<region>`` (``test_ade@textureless``). Its direction decides
the verdict of a difference: for a lower-is-better metric an interval entirely below 0 is
"better", entirely above 0 "worse". Metrics without a direction (parameter count, training
time) are reported but not judged.
"""

from __future__ import annotations

from dataclasses import dataclass

from mvskit.compare.records import ALL

LOWER = "lower"
HIGHER = "higher"

#: What a metric's paired bootstrap resamples.
VIEW = "view"
SCAN = "scan"


@dataclass(frozen=True)
class Metric:
    """One metric of a comparison.

    Attributes:
        key: the per-seed summary's key in :attr:`RunResult.metrics`.
        title: the report's column title.
        fmt: format of its values.
        better: ``"lower"``, ``"higher"`` or ``None`` (reported, not judged).
        unit: what the paired bootstrap resamples: ``"view"`` (depth metrics, from the
            per-view records), ``"scan"`` (cloud metrics, per-scan records) or ``None``
            (seed level only).
        field: the name of the metric in a view or scan record.
    """

    key: str
    title: str
    fmt: str
    better: str | None
    unit: str | None = None
    field: str = ""


METRICS: tuple[Metric, ...] = (
    Metric("parameters", "params", "{:,.0f}", None),
    Metric("steps", "steps", "{:.0f}", None),
    Metric("final_train_loss", "train loss", "{:.3f}", LOWER),
    Metric("test_ade", "depth ade", "{:.2f}", LOWER, VIEW, "ade"),
    Metric("test_tde_1", "tde>1 %", "{:.1f}", LOWER, VIEW, "tde_1"),
    Metric("test_tde_2", "tde>2 %", "{:.1f}", LOWER, VIEW, "tde_2"),
    Metric("test_tde_4", "tde>4 %", "{:.1f}", LOWER, VIEW, "tde_4"),
    Metric("test_tde_8", "tde>8 %", "{:.1f}", LOWER, VIEW, "tde_8"),
    Metric("test_tde_16", "tde>16 %", "{:.1f}", LOWER, VIEW, "tde_16"),
    Metric("cloud_accuracy", "acc", "{:.3f}", LOWER, SCAN, "accuracy"),
    Metric("cloud_completeness", "comp", "{:.3f}", LOWER, SCAN, "completeness"),
    Metric("cloud_overall", "overall", "{:.3f}", LOWER, SCAN, "overall"),
    Metric("cloud_points", "points", "{:,.0f}", None, SCAN, "points"),
    Metric("forward_seconds", "forward s", "{:.3f}", LOWER),
    Metric("forward_peak_mib", "peak MiB", "{:.0f}", LOWER),
    Metric("forward_mib", "forward MiB", "{:.0f}", LOWER),
    Metric("train_seconds", "train s", "{:.0f}", None),
    Metric("test_seconds_per_view", "test s/view", "{:.3f}", None),
)

BY_KEY = {m.key: m for m in METRICS}

#: Metric groups the column lists below are made of.
DEPTH_COLUMNS = ("test_ade", "test_tde_2", "test_tde_8")
CLOUD_COLUMNS = ("cloud_accuracy", "cloud_completeness", "cloud_overall")
COST_COLUMNS = ("forward_seconds", "forward_peak_mib")

#: Columns of the table of means, in order (absent ones are left out).
SUMMARY_COLUMNS = (
    "parameters",
    "final_train_loss",
    *DEPTH_COLUMNS,
    *CLOUD_COLUMNS,
    *COST_COLUMNS,
    "train_seconds",
)

#: Columns of the paired differences over seeds.
DIFFERENCE_COLUMNS = ("final_train_loss", *DEPTH_COLUMNS, *CLOUD_COLUMNS, *COST_COLUMNS)

#: Columns of the paired bootstrap over test views and scans.
BOOTSTRAP_COLUMNS = (*DEPTH_COLUMNS, *CLOUD_COLUMNS)

#: Depth metrics shown per phenomenon region (results.json has every one).
REGION_COLUMNS = DEPTH_COLUMNS

#: Headline metrics of the summary paragraph and the plots.
HEADLINE = ("test_ade", "test_tde_8", "cloud_overall")


def quantity(key: str, region: str = ALL) -> str:
    """The quantity of metric ``key`` over ``region`` (``test_ade@textureless``)."""
    return key if region == ALL else f"{key}@{region}"


def split(q: str) -> tuple[str, str]:
    """``(metric key, region)`` of a quantity."""
    key, _, region = q.partition("@")
    return key, region or ALL


def metric(q: str) -> Metric:
    """The metric of a quantity; a key not in :data:`METRICS` has no direction."""
    key, _ = split(q)
    return BY_KEY.get(key, Metric(key, key, "{:.4g}", None))


def depth_key(field: str) -> str:
    """The summary key of a view record's metric (``ade`` -> ``test_ade``)."""
    return f"test_{field}"


def title(q: str) -> str:
    key, region = split(q)
    base = metric(key).title
    return base if region == ALL else f"{base} [{region}]"
