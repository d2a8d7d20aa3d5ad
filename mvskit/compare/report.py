"""The report of a comparison: ``report.md``, ``results.csv``, ``results.json`` and plots,
written from :class:`~mvskit.compare.records.ComparisonResults` alone.

Every sentence of the report's summary is generated from the numbers of
:func:`~mvskit.compare.analysis.analyse`; :func:`rewrite_report` recomputes the report from
a comparison folder's ``results.json`` without training anything.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

from mvskit.compare import metrics as M
from mvskit.compare.analysis import Analysis, Difference, analyse
from mvskit.compare.records import ALL, ComparisonResult, ComparisonResults
from mvskit.compare.stats import BETTER, NO_DIFFERENCE, NOT_TESTED, WORSE, Interval
from mvskit.utils.atomic import atomic_path, atomic_write_text

# ---------------------------------------------------------------- numbers as text


def _decimals(*values: float) -> int:
    """Decimals that give the largest of ``values`` three significant digits (0 to 6)."""
    biggest = max((abs(v) for v in values if math.isfinite(v)), default=0.0)
    if biggest == 0:
        return 2
    return max(0, min(6, 2 - math.floor(math.log10(biggest))))


def signed(value: float, decimals: int) -> str:
    """``+0.52``, ``-0.10``; a value that rounds to zero is ``0.00`` without a sign."""
    text = f"{value:+.{decimals}f}"
    return text[1:] if float(text) == 0 else text


def plural(n: int, word: str, many: str | None = None) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {many or word + 's'}"


def mean_cell(estimate: float, low: float | None, high: float | None, fmt: str) -> str:
    """``12.34 [11.20, 13.48]``; ``12.34 (not tested)`` without an interval (one seed);
    ``12.34 (every seed)`` where every seed gave the same value."""
    text = fmt.format(estimate)
    if low is None or high is None:
        return f"{text} ({NOT_TESTED})"
    if low == high:
        return f"{text} (every seed)"
    bounds = fmt.replace(",", "")
    return f"{text} [{bounds.format(low)}, {bounds.format(high)}]"


def interval_text(interval: Interval) -> str:
    """``+0.52 [+0.10, +0.94]`` (three significant digits), or ``+0.52`` untested."""
    d = _decimals(interval.estimate, interval.low, interval.high)
    if not interval.tested:
        return signed(interval.estimate, d)
    return f"{signed(interval.estimate, d)} [{signed(interval.low, d)}, {signed(interval.high, d)}]"


def difference_cell(diff: Difference) -> str:
    """``+0.52 [+0.10, +0.94] worse``; ``+0.52 (not tested)``."""
    if not diff.interval.tested:
        if not math.isfinite(diff.interval.estimate):
            return "-"
        return f"{interval_text(diff.interval)} ({NOT_TESTED})"
    return f"{interval_text(diff.interval)} {diff.verdict}".rstrip()


# ---------------------------------------------------------------- tables


def _table(head: list[str], body: list[list[str]]) -> list[str]:
    return [
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
        *("| " + " | ".join(cells) + " |" for cells in body),
    ]


def markdown_table(rows: list[dict[str, Any]]) -> str:
    """The table of means: per variant the mean over seeds and, with two seeds or more,
    its 95 % interval in brackets (``rows`` as :meth:`Analysis.rows` makes them)."""
    keys = [k for k in M.SUMMARY_COLUMNS if any(k in r for r in rows)]
    body = []
    for row in rows:
        cells = [row["variant"], str(row.get("seeds", ""))]
        for key in keys:
            if key not in row:
                cells.append("-")
                continue
            fmt = M.BY_KEY[key].fmt
            cells.append(
                mean_cell(row[key], row.get(f"{key}_ci_low"), row.get(f"{key}_ci_high"), fmt)
            )
        body.append(cells)
    return "\n".join(_table(["variant", "seeds", *(M.BY_KEY[k].title for k in keys)], body))


def difference_table(
    analysis: Analysis, table: dict[tuple[str, str], Difference], keys: list[str]
) -> str:
    present = [q for q in keys if any((v, q) in table for v in analysis.variants)]
    body = _difference_rows(analysis, table, present)
    return "\n".join(_table(["variant", *(M.title(q) for q in present)], body))


def _difference_rows(
    analysis: Analysis, table: dict[tuple[str, str], Difference], keys: list[str]
) -> list[list[str]]:
    """One row per variant but the reference: its name, then a cell per key."""
    rows = []
    for name in analysis.variants:
        if name == analysis.reference:
            continue
        cells = [name]
        for q in keys:
            diff = table.get((name, q))
            cells.append(difference_cell(diff) if diff is not None else "-")
        rows.append(cells)
    return rows


def region_tables(analysis: Analysis) -> list[str]:
    """Per depth metric: means by region, paired differences over seeds and the paired
    bootstrap over views, regions as columns."""
    regions = analysis.regions
    lines: list[str] = []
    share = analysis.region_pixels
    if share:
        lines += [
            "Share of the valid ground-truth pixels in each region, and the test views that "
            "have some (the reference's first run):",
            "",
            *_table(
                ["", *regions],
                [
                    [
                        "pixels",
                        *(f"{100 * share[r][0]:.1f} %" if r in share else "-" for r in regions),
                    ],
                    ["views", *(str(share[r][1]) if r in share else "-" for r in regions)],
                ],
            ),
            "",
        ]
    for key in M.REGION_COLUMNS:
        qs = [M.quantity(key, r) for r in regions]
        if not any((v, q) in analysis.summary for v in analysis.variants for q in qs):
            continue
        m = M.BY_KEY[key]
        body = []
        for name in analysis.variants:
            cells = [name]
            for q in qs:
                s = analysis.summary.get((name, q))
                if s is None or not math.isfinite(s.estimate):
                    cells.append("-")
                else:
                    cells.append(
                        mean_cell(
                            s.estimate,
                            s.low if s.tested else None,
                            s.high if s.tested else None,
                            m.fmt,
                        )
                    )
            body.append(cells)
        lines += [
            f"**{m.title}**, mean [95 % CI] over seeds:",
            "",
            *_table(["variant", *regions], body),
            "",
        ]
        for label, table in (
            ("paired difference over seeds", analysis.seeds),
            ("paired bootstrap over test views", analysis.bootstrap),
        ):
            body = _difference_rows(analysis, table, qs)
            if body:
                lines += [
                    f"{m.title}, {label} against `{analysis.reference}`:",
                    "",
                    *_table(["variant", *regions], body),
                    "",
                ]
    return lines


# ---------------------------------------------------------------- words


def _judged(analysis: Analysis, columns: tuple[str, ...]) -> list[str]:
    qs = list(columns)
    if len(analysis.regions) > 1:
        qs += [M.quantity(k, r) for k in M.REGION_COLUMNS for r in analysis.regions if r != ALL]
    return [q for q in qs if M.metric(q).better is not None]


def _listing(items: list[tuple[str, Difference]]) -> str:
    """``depth ade (all pixels +0.52 [+0.10, +0.94]; textureless +0.61 [...]) and tde>8 %
    (...)``."""
    groups: dict[str, list[str]] = {}
    for q, diff in items:
        key, region = M.split(q)
        if M.metric(key).unit != M.VIEW:
            where = ""
        else:
            where = "all pixels " if region == ALL else f"{region} "
        groups.setdefault(M.metric(key).title, []).append(f"{where}{interval_text(diff.interval)}")
    parts = [f"{name} ({'; '.join(regions)})" for name, regions in groups.items()]
    return parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " and " + parts[-1]


def _sentence(
    analysis: Analysis, table: dict[tuple[str, str], Difference], name: str, qs: list[str]
) -> str | None:
    cells = [(q, table[(name, q)]) for q in qs if (name, q) in table]
    if not cells:
        return None
    tested = [(q, d) for q, d in cells if d.verdict != NOT_TESTED]
    if not tested:
        return NOT_TESTED + (
            " (one seed)" if table is analysis.seeds else " (fewer than two test units)"
        )
    worse = [(q, d) for q, d in tested if d.verdict == WORSE]
    better = [(q, d) for q, d in tested if d.verdict == BETTER]
    same = [q for q, d in tested if d.verdict == NO_DIFFERENCE]
    parts = []
    if better:
        parts.append(f"better in {_listing(better)}")
    if worse:
        parts.append(f"worse in {_listing(worse)}")
    if same and (better or worse):
        parts.append(f"no detectable difference in the other {len(same)} of {len(tested)}")
    elif same:
        parts.append(
            f"no detectable difference in the {plural(len(same), 'quantity', 'quantities')} tested"
        )
    untested = len(cells) - len(tested)
    if untested:
        parts.append(f"{untested} not tested")
    return "; ".join(parts)


def summary_paragraph(results: ComparisonResults, analysis: Analysis) -> list[str]:
    """What the comparison found, in words, from the numbers (every variant against the
    reference: paired over seeds, then over test views and scans)."""
    seeds = len(results.seeds)
    ref = analysis.reference
    conf = f"{100 * analysis.confidence:g} %"
    seed_qs = _judged(analysis, M.DIFFERENCE_COLUMNS)
    boot_qs = _judged(analysis, M.BOOTSTRAP_COLUMNS)
    regions = [r for r in analysis.regions if r != ALL]
    lines = [
        f"Which differences from `{ref}` are detectable at {conf} "
        f"({plural(seeds, 'seed')}"
        + (f"; phenomenon regions: {', '.join(regions)}" if regions else "")
        + "; no correction for the number of comparisons, see *How to read this*):",
        "",
    ]
    detected = 0
    for name in analysis.variants:
        if name == ref:
            continue
        over_seeds = _sentence(analysis, analysis.seeds, name, seed_qs)
        over_views = _sentence(analysis, analysis.bootstrap, name, boot_qs)
        text = f"- `{name}`"
        if over_seeds is not None:
            text += f": paired over seeds, {over_seeds}."
        if over_views is not None:
            text += f" Paired bootstrap over test views and scans, {over_views}."
        lines.append(text)
        detected += sum(
            1
            for table, qs in ((analysis.seeds, seed_qs), (analysis.bootstrap, boot_qs))
            for q in qs
            if (name, q) in table and table[(name, q)].verdict in (BETTER, WORSE)
        )
    if len(analysis.variants) < 2:
        lines.append("- only one variant: nothing to compare.")
    if seeds < 2:
        lines += [
            "",
            "With one seed the differences over seeds are not tested: the run-to-run "
            "variation of training is unknown, so no interval can say whether a difference "
            "between variants is more than that variation. The bootstrap over test views "
            "holds the trained networks fixed and does not measure it either. Add seeds "
            "(`seeds: [0, 1, 2]`, or `--seeds 0 1 2`).",
        ]
    elif detected == 0 and len(analysis.variants) > 1:
        lines += ["", f"No difference from `{ref}` is detectable at {conf}."]
    return lines


def how_to_read(results: ComparisonResults, analysis: Analysis) -> list[str]:
    s = results.statistics
    conf = f"{100 * s.confidence:g} %"
    return [
        "## How to read this",
        "",
        f"- **Mean [{conf} CI] over seeds**: mean ± t · s / √n over the n seeds, with s the "
        "sample standard deviation (n − 1 in its denominator) and t the two-sided Student-t "
        f"quantile for {conf} with df = n − 1 (12.71 for 2 seeds, 4.30 for 3, 2.78 for 5). "
        "It describes how much training with another seed (initialisation, augmentation) "
        "moves the number on this data with this recipe; it assumes roughly normal per-seed "
        "values, and with 2 or 3 seeds it is wide.",
        "- **Paired difference over seeds**: d_k = variant − reference for each seed k "
        "(both trained with the same seed on the same samples in the same order), and the same "
        "t interval over the d_k. Pairing removes what both runs of a seed share.",
        f"- **Paired bootstrap**: {s.resamples} resamples of the test views (for cloud "
        "metrics: of the test scans) drawn with replacement, the same draw for both variants "
        "and every seed; the statistic is the mean over seeds and drawn views of the per-view "
        f"difference; the interval is its {100 * (1 - s.confidence) / 2:g}th and "
        f"{100 * (1 + s.confidence) / 2:g}th percentiles (random generator seed "
        f"{s.seed}). It says how much the answer depends on which test views were drawn, "
        "for these trained networks: it does not include training variation beyond the "
        "seeds pooled in, and views of one scan are correlated, so it is narrower than a "
        "fresh test set would justify.",
        "- **Verdict**: *better* or *worse* when the interval of the difference excludes 0, "
        "in the metric's direction (every depth, cloud, loss, time and memory metric here "
        "is lower-is-better); *no detectable difference* when it includes 0, which means the "
        "data cannot tell the variants apart at this level, not that they are equal; *not "
        "tested* without an interval (one seed; forward time and memory are measured on the "
        "first seed's network only; a bootstrap needs two test units).",
        "- **No multiple-comparison correction**: each cell is tested on its own at "
        f"{conf}, so among many cells without a true difference about "
        f"{100 * (1 - s.confidence):g} % are expected to read better or worse by chance. "
        "Trust a difference that is consistent across related metrics, regions and both "
        "tests more than an isolated one.",
        "- Depth errors are over the test views' valid ground truth (dataset units), averaged "
        "per view; a region's numbers are over the valid pixels inside its mask, averaged over "
        "the views where it has some. Point-cloud accuracy, completeness and overall follow "
        "the DTU protocol without observation masks. Every number is in `results.json`.",
        "",
    ]


def _variants(results: ComparisonResults) -> list[str]:
    lines = ["## Variants", ""]
    for v in results.variants:
        if not v.trained:
            lines.append(f"- `{v.name}`: {v.changes} (seeds as above)")
            continue
        lines.append(
            f"- `{v.name}`: " + (", ".join(f"`{o}`" for o in v.overrides) or "the base config")
        )
        if v.differences:
            lines.append(f"  (resolved settings that differ: {', '.join(v.differences)})")
    return [*lines, ""]


def report_text(results: ComparisonResults, analysis: Analysis, plots: list[Path]) -> str:
    ref = analysis.reference
    seeds = ", ".join(map(str, results.seeds))
    lines = [
        f"# {results.name}",
        "",
        *([results.description, ""] if results.description else []),
        "## Summary",
        "",
        *summary_paragraph(results, analysis),
        "",
        *([f"Data: {results.data}.", ""] if results.data else []),
        f"Base config: `{results.base}`; common overrides: "
        f"{', '.join(f'`{o}`' for o in results.set) or 'none'}; seeds: {seeds}. Every "
        "variant trains on the same samples in the same order with the same optimiser and "
        "number of steps.",
        "",
        f"## Mean [{100 * analysis.confidence:g} % CI] over seeds",
        "",
        markdown_table(analysis.rows(results)),
        "",
    ]
    if len(analysis.variants) > 1:
        lines += [
            f"## Paired differences against `{ref}` (same seed)",
            "",
            "Variant minus reference, mean over seeds [95 % CI], and the verdict.",
            "",
            difference_table(analysis, analysis.seeds, list(M.DIFFERENCE_COLUMNS)),
            "",
        ]
        if analysis.bootstrap:
            views, scans = len(analysis.units.get(M.VIEW, [])), len(analysis.units.get(M.SCAN, []))
            lines += [
                f"## Paired bootstrap over test views and scans against `{ref}`",
                "",
                f"{results.statistics.resamples} resamples of "
                + " and ".join(
                    [
                        *([f"{plural(views, 'test view')} (depth metrics)"] if views else []),
                        *([f"{plural(scans, 'test scan')} (cloud metrics)"] if scans else []),
                    ]
                )
                + ", seeds pooled; variant minus reference.",
                "",
                difference_table(analysis, analysis.bootstrap, list(M.BOOTSTRAP_COLUMNS)),
                "",
            ]
    if len(analysis.regions) > 1:
        lines += ["## Phenomenon regions", "", *region_tables(analysis)]
    lines += how_to_read(results, analysis)
    lines += _variants(results)
    lines += ["## Plots", "", *(f"![{p.stem}](plots/{p.name})" for p in plots), ""]
    return "\n".join(lines)


# ---------------------------------------------------------------- plots


def _interval_point(ax: Any, x: float, interval: Any, color: str) -> None:
    """An estimate with its interval as an error bar, or a hollow point labelled "not
    tested" where there is no interval (never a bar of zero height)."""
    if interval.tested:
        ax.errorbar(
            [x],
            [interval.estimate],
            yerr=[[interval.estimate - interval.low], [interval.high - interval.estimate]],
            fmt="o",
            color=color,
            capsize=5,
            zorder=3,
        )
        return
    ax.plot([x], [interval.estimate], "o", mfc="white", color=color, zorder=3)
    ax.annotate(
        NOT_TESTED,
        (x, interval.estimate),
        textcoords="offset points",
        xytext=(0, 8),
        ha="center",
        fontsize=7,
    )


def _save(fig: Any, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    return path


def _plots(results: ComparisonResults, analysis: Analysis, folder: Path) -> list[Path]:
    import matplotlib  # lazy: matplotlib is slow to import and only the plots need it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: as above

    folder.mkdir(parents=True, exist_ok=True)
    written = []
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for name in analysis.variants:
        for r in (r for r in results.runs if r.variant == name):
            if not r.curve:
                continue
            steps, losses = zip(*r.curve)
            k = max(1, len(losses) // 20)
            smooth = [
                sum(losses[max(0, i - k) : i + 1]) / len(losses[max(0, i - k) : i + 1])
                for i in range(len(losses))
            ]
            ax.plot(steps, smooth, label=f"{r.variant} (seed {r.seed})")
    ax.set_xlabel("step")
    ax.set_ylabel("training loss (moving average)")
    if ax.lines:
        ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    written.append(_save(fig, folder / "loss.png"))
    plt.close(fig)

    keys = [
        k
        for k in (*M.HEADLINE, "forward_seconds")
        if any((v, k) in analysis.summary for v in analysis.variants)
    ]
    conf = f"{100 * analysis.confidence:g} %"
    if keys:
        fig, axes = plt.subplots(1, len(keys), figsize=(3.4 * len(keys), 3.6), squeeze=False)
        for ax, key in zip(axes[0], keys):
            names = [v for v in analysis.variants if (v, key) in analysis.summary]
            for x, name in enumerate(names):
                s = analysis.summary[(name, key)]
                seeds = list(analysis.values[(name, key)].values())
                jitter = [
                    x + 0.12 * (i - (len(seeds) - 1) / 2) / max(1, len(seeds))
                    for i in range(len(seeds))
                ]
                ax.scatter(jitter, seeds, s=10, color="#999999", zorder=2)
                _interval_point(ax, x, s, "#4c72b0")
            ax.set_xticks(range(len(names)), names, rotation=30, fontsize=8)
            ax.set_xlim(-0.6, len(names) - 0.4)
            ax.set_title(f"{M.title(key)}, mean and {conf} CI", fontsize=9)
            ax.grid(alpha=0.3, axis="y")
        fig.tight_layout()
        written.append(_save(fig, folder / "metrics.png"))
        plt.close(fig)

    others = [v for v in analysis.variants if v != analysis.reference]
    keys = [k for k in M.HEADLINE if any((v, k) in analysis.seeds for v in others)]
    if keys and others:
        fig, axes = plt.subplots(1, len(keys), figsize=(3.4 * len(keys), 3.6), squeeze=False)
        for ax, key in zip(axes[0], keys):
            names = [v for v in others if (v, key) in analysis.seeds]
            ax.axhline(0.0, color="black", lw=0.8)
            for x, name in enumerate(names):
                for dx, table, color in (
                    (-0.12, analysis.seeds, "#4c72b0"),
                    (0.12, analysis.bootstrap, "#dd8452"),
                ):
                    diff = table.get((name, key))
                    if diff is None or not math.isfinite(diff.interval.estimate):
                        continue
                    _interval_point(ax, x + dx, diff.interval, color)
            ax.set_xticks(range(len(names)), names, rotation=30, fontsize=8)
            ax.set_xlim(-0.6, len(names) - 0.4)
            ax.set_title(f"Δ {M.title(key)} vs {analysis.reference}", fontsize=9)
            ax.grid(alpha=0.3, axis="y")
        axes[0][0].plot([], [], "o", color="#4c72b0", label="over seeds")
        axes[0][0].plot([], [], "o", color="#dd8452", label="bootstrap over views")
        axes[0][0].legend(fontsize=7)
        fig.tight_layout()
        written.append(_save(fig, folder / "differences.png"))
        plt.close(fig)
    return written


# ---------------------------------------------------------------- files


def write_csv(rows: list[dict[str, Any]], path: Path) -> None:
    fixed = ["variant", "seeds", "changes"]
    keys = [*fixed, *sorted({k for r in rows for k in r} - set(fixed))]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=keys, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def write_report(
    results: ComparisonResults,
    out: Path,
    *,
    analysis: Analysis | None = None,
    write_results: bool = True,
) -> Path:
    """Writes ``results.json`` (unless ``write_results`` is false), ``results.csv``,
    ``plots/`` and ``report.md`` into ``out``; returns the report's path."""
    out = Path(out)
    analysis = analysis or analyse(results)
    if write_results:
        atomic_write_text(
            out / "results.json",
            json.dumps(
                {**results.to_dict(), "statistics": analysis.to_dict()}, indent=1, allow_nan=False
            ),
        )
    write_csv(analysis.rows(results), out / "results.csv")
    plots = _plots(results, analysis, out / "plots")
    report = out / "report.md"
    atomic_write_text(report, report_text(results, analysis, plots))
    return report


def rewrite_report(out: str | Path) -> ComparisonResult:
    """Recomputes ``report.md``, ``results.csv`` and the plots of a comparison folder from
    its ``results.json`` alone (nothing is trained; ``results.json`` is left as it is)."""
    out = Path(out)
    results = ComparisonResults.load(out / "results.json")
    analysis = analyse(results)
    report = write_report(results, out, analysis=analysis, write_results=False)
    return ComparisonResult(results, out, analysis.rows(results), report)
