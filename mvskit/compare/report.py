"""Tables and plots of a comparison."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mvskit.utils.atomic import atomic_path, atomic_write_text

if TYPE_CHECKING:
    from mvskit.compare.data import ComparisonData
    from mvskit.compare.runner import RunResult
    from mvskit.compare.spec import ComparisonSpec

#: (key, column title, format, lower is better) of the table, in order; absent keys are left out.
COLUMNS: list[tuple[str, str, str, bool | None]] = [
    ("parameters", "params", "{:,.0f}", None),
    ("final_train_loss", "train loss", "{:.3f}", True),
    ("test_ade", "depth ade", "{:.2f}", True),
    ("test_tde_2", "tde>2 %", "{:.1f}", True),
    ("test_tde_8", "tde>8 %", "{:.1f}", True),
    ("cloud_accuracy", "acc", "{:.3f}", True),
    ("cloud_completeness", "comp", "{:.3f}", True),
    ("cloud_overall", "overall", "{:.3f}", True),
    ("forward_seconds", "forward s", "{:.3f}", True),
    ("forward_peak_mib", "peak MiB", "{:.0f}", True),
    ("train_seconds", "train s", "{:.0f}", None),
]

HEADLINE = ("test_ade", "cloud_overall")


def _cell(row: dict[str, Any], key: str, fmt: str) -> str:
    if key not in row:
        return "-"
    text = fmt.format(row[key])
    if f"{key}_std" in row:
        text += " ± " + fmt.format(row[f"{key}_std"]).replace(",", "")
    return text


def markdown_table(rows: list[dict[str, Any]]) -> str:
    columns = [c for c in COLUMNS if any(c[0] in r for r in rows)]
    head = ["variant", *[c[1] for c in columns]]
    ref = rows[0] if rows else {}
    deltas = [k for k in HEADLINE if k in ref]
    head += [f"Δ {dict((c[0], c[1]) for c in COLUMNS)[k]}" for k in deltas]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        cells = [row["variant"], *[_cell(row, k, f) for k, _, f, _ in columns]]
        for k in deltas:
            if k in row and ref.get(k):
                cells.append(f"{100 * (row[k] - ref[k]) / abs(ref[k]):+.1f} %")
            else:
                cells.append("-")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _plots(runs: list[RunResult], rows: list[dict[str, Any]], folder: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    written = []
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for row in rows:
        for r in (r for r in runs if r.variant == row["variant"]):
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
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    written.append(_save(fig, folder / "loss.png"))
    plt.close(fig)
    keys = [
        k
        for k in ("test_ade", "test_tde_8", "cloud_overall", "forward_seconds")
        if any(k in r for r in rows)
    ]
    if keys:
        fig, axes = plt.subplots(1, len(keys), figsize=(3.2 * len(keys), 3.4), squeeze=False)
        titles = {c[0]: c[1] for c in COLUMNS}
        for ax, key in zip(axes[0], keys):
            names = [r["variant"] for r in rows if key in r]
            values = [r[key] for r in rows if key in r]
            errs = [r.get(f"{key}_std", 0.0) for r in rows if key in r]
            ax.bar(names, values, yerr=errs, color="#4c72b0", capsize=4)
            ax.set_title(f"{titles.get(key, key)} (lower is better)", fontsize=9)
            ax.tick_params(axis="x", labelrotation=30, labelsize=8)
        fig.tight_layout()
        written.append(_save(fig, folder / "metrics.png"))
        plt.close(fig)
    return written


def _save(fig: Any, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    return path


def write_report(
    spec: ComparisonSpec,
    data: ComparisonData,
    runs: list[RunResult],
    rows: list[dict[str, Any]],
    out: Path,
) -> Path:
    """Writes ``results.json``, ``results.csv``, ``plots/`` and ``report.md``."""
    atomic_write_text(
        out / "results.json",
        json.dumps(
            {"name": spec.name, "rows": rows, "runs": [r.to_dict() for r in runs]}, indent=2
        ),
    )
    fixed = ["variant", "seeds", "changes"]
    keys = [*fixed, *sorted({k for r in rows for k in r} - set(fixed))]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=keys, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(out / "results.csv", buf.getvalue())
    plots = _plots(runs, rows, out / "plots")
    lines = [
        f"# {spec.name}",
        "",
        spec.description,
        "",
        f"Data: {data.description}.",
        "",
        f"Base config: `{spec.base}`; common overrides: "
        f"{', '.join(f'`{o}`' for o in spec.set) or 'none'}; seeds: "
        f"{', '.join(map(str, spec.seeds))}. Every variant trains on the same samples "
        "in the same order with the same optimiser and number of steps.",
        "",
        markdown_table(rows),
        "",
        "Depth errors are over the test views' valid ground truth (dataset units); "
        "point-cloud accuracy, completeness and overall follow the DTU protocol "
        "without observation masks; forward time and peak memory are one fresh "
        "process per variant at the test image size. Δ columns compare with the "
        f"first variant (`{rows[0]['variant'] if rows else ''}`).",
        "",
        *(
            [
                "With a single seed there is no spread to compare against: differences of a "
                "few percent between briefly trained variants are within their run-to-run "
                "variation. Add seeds (`seeds: [0, 1, 2]`) for means and standard deviations.",
                "",
            ]
            if len(spec.seeds) == 1
            else []
        ),
        "## Variants",
        "",
    ]
    for variant, overrides in spec.variants.items():
        changed = spec.differences(variant)
        lines.append(
            f"- `{variant}`: " + (", ".join(f"`{o}`" for o in overrides) or "the base config")
        )
        if changed:
            lines.append(f"  (resolved settings that differ: {', '.join(changed)})")
    lines += ["", "## Plots", ""] + [f"![{p.stem}](plots/{p.name})" for p in plots] + [""]
    report = out / "report.md"
    atomic_write_text(report, "\n".join(lines))
    return report
