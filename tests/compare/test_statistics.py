"""The statistics of a comparison: intervals recomputed independently, verdicts, identical
variants, one seed, --report-only and --jobs."""

from __future__ import annotations

import json
import math
import re
import shutil
import statistics
from pathlib import Path

import numpy as np
import pytest
import yaml

from mvskit.cli import main as cli
from mvskit.compare import ComparisonData, ComparisonSpec, rewrite_report, run_comparison
from mvskit.compare.runner import run_one
from mvskit.compare.stats import (
    NO_DIFFERENCE,
    NOT_TESTED,
    bootstrap_weights,
    paired_bootstrap,
    t_interval,
    verdict,
)
from mvskit.kernel.config import ConfigError
from mvskit.synth import generate
from tests.compare.common import TINY

FPN = "model.feature.type=mvskit.fpn"

#: Two-sided 95 % Student-t quantiles t(0.975, df), typed to ten digits from a table
#: (three digits moved an interval end across the rounding of a printed cell).
T975 = {1: 12.7062047362, 2: 4.3026527297, 3: 3.1824463053, 4: 2.7764451052, 5: 2.5705818366}

#: The report's column titles and the metric keys they show.
TITLES = {
    "train loss": "final_train_loss",
    "depth ade": "test_ade",
    "tde>2 %": "test_tde_2",
    "tde>8 %": "test_tde_8",
    "acc": "cloud_accuracy",
    "comp": "cloud_completeness",
    "overall": "cloud_overall",
}
FIELDS = {"test_ade": "ade", "test_tde_2": "tde_2", "test_tde_8": "tde_8"}
NUMBER = r"[+-]?\d[\d,]*(?:\.\d+)?"


def _write_spec(folder: Path, variants: dict[str, list[str]], **extra) -> Path:
    data = {
        "name": "stats",
        "base": "icg_mvsnet",
        "set": TINY,
        "variants": variants,
        "seeds": [0, 1],
        "bench": {"enabled": False},
        "untrained": False,
        **extra,
    }
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "spec.yaml"
    path.write_text(yaml.dump(data, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("stats") / "data"
    generate(
        root,
        scenes=2,
        views=3,
        size=(64, 64),
        seed=1,
        lights=1,
        phenomena="textureless,occlusion",
        progress=False,
    )
    return root


@pytest.fixture(scope="module")
def serial(data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """icg, an identical copy of it, and a plain-FPN variant, 2 seeds, serial."""
    folder = tmp_path_factory.mktemp("serial")
    spec = ComparisonSpec.load(
        _write_spec(folder, {"icg": [], "same": [], "plain_fpn": [FPN]}, untrained=True)
    )
    run_comparison(
        spec, ComparisonData.from_synthetic(data_dir), folder / "out", progress=False, log=_quiet
    )
    return folder / "out"


def _quiet(message: str) -> None:
    pass


# ---------------------------------------------------------------- an independent reading


def _tables(report: str) -> dict[str, list[dict[str, str]]]:
    """Every markdown table of the report under the line that introduces it."""
    out: dict[str, list[dict[str, str]]] = {}
    lines = report.splitlines()
    title = ""
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("|") and i + 1 < len(lines) and lines[i + 1].startswith("|---"):
            head = [c.strip() for c in line.strip("|").split("|")]
            rows = []
            i += 2
            while i < len(lines) and lines[i].startswith("|"):
                cells = [c.strip() for c in lines[i].strip("|").split("|")]
                rows.append(dict(zip(head, cells)))
                i += 1
            out[title] = rows
            continue
        if line.strip():
            title = line.strip()
        i += 1
    return out


def _numbers(cell: str) -> tuple[list[float], int]:
    """The numbers of a cell and the decimals they are printed with."""
    found = re.findall(NUMBER, cell.split("(")[0])
    decimals = max((len(x.split(".")[1]) if "." in x else 0 for x in found), default=0)
    return [float(x.replace(",", "")) for x in found], decimals


def _close(cell: str, expected: list[float]) -> None:
    got, decimals = _numbers(cell)
    assert len(got) == len(expected), (cell, expected)
    for g, e in zip(got, expected):
        assert abs(g - e) <= 0.5 * 10**-decimals + 1e-9 * abs(e), (cell, expected)


def _t(values: list[float]) -> tuple[float, float, float]:
    """Mean and 95 % Student-t interval, with the typed quantile."""
    n = len(values)
    mean = statistics.fmean(values)
    half = T975[n - 1] * statistics.stdev(values) / math.sqrt(n)
    return mean, mean - half, mean + half


def _verdict(low: float, high: float) -> str:
    """Lower is better for every metric the report judges."""
    if low > 0:
        return "worse"
    if high < 0:
        return "better"
    return NO_DIFFERENCE


def _bootstrap(ref: np.ndarray, other: np.ndarray, resamples: int, seed: int, stream: int):
    """The documented resampling, one resample at a time."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, stream]))
    draws = rng.integers(0, ref.shape[1], size=(resamples, ref.shape[1]))
    diffs = other - ref
    stats = []
    for draw in draws:
        chosen = diffs[:, draw].ravel()
        chosen = chosen[np.isfinite(chosen)]
        if chosen.size:
            stats.append(chosen.mean())
    finite = diffs[np.isfinite(diffs)]
    return finite.mean(), *np.percentile(stats, [2.5, 97.5])


def _per_seed(saved: dict, variant: str, key: str) -> dict[int, float]:
    return {
        r["seed"]: r["metrics"][key]
        for r in saved["runs"]
        if r["variant"] == variant and r["metrics"].get(key) is not None
    }


def _per_view(saved: dict, variant: str, field: str, region: str) -> dict[int, dict]:
    out: dict[int, dict] = {}
    for r in saved["runs"]:
        if r["variant"] == variant:
            out[r["seed"]] = {
                (v["scan"], v["view"]): v["regions"].get(region, {}).get(field) for v in r["views"]
            }
    return out


def _per_scan(saved: dict, variant: str, field: str) -> dict[int, dict]:
    return {
        r["seed"]: {s["scan"]: s["metrics"].get(field) for s in r["scans"]}
        for r in saved["runs"]
        if r["variant"] == variant
    }


def _units(run: dict, views: bool) -> list:
    if views:
        return [(v["scan"], v["view"]) for v in run["views"]]
    return [s["scan"] for s in run["scans"]]


def _nan(value: float | None) -> float:
    return math.nan if value is None else value


def _check_difference(cell: str, d: list[float]) -> None:
    """A paired difference over seeds: its mean, t interval and verdict."""
    if len(d) == 1:
        assert cell.endswith(f"({NOT_TESTED})"), cell
        _close(cell, [d[0]])
        return
    mean, low, high = _t(d)
    _close(cell, [mean, low, high])
    assert cell.endswith(_verdict(low, high)), cell


def check_report(folder: Path) -> int:
    """Recomputes every interval and verdict of ``folder/report.md`` from its
    ``results.json`` with the formulas written out here; returns the cells checked."""
    saved = json.loads((folder / "results.json").read_text())
    tables = _tables((folder / "report.md").read_text())
    ref = saved["variants"][0]["name"]
    resamples = saved["statistics_settings"]["resamples"]
    seed = saved["statistics_settings"]["bootstrap_seed"]
    checked = 0
    # the per-seed summaries are the means of the per-view numbers
    for r in (r for r in saved["runs"] if r["views"]):
        for key, field in FIELDS.items():
            values = [v["regions"]["all"][field] for v in r["views"]]
            values = [x for x in values if x is not None]
            assert r["metrics"][key] == pytest.approx(statistics.fmean(values), rel=1e-12)
    means = tables["## Mean [95 % CI] over seeds"]
    for row in means:
        for title, key in TITLES.items():
            values = list(_per_seed(saved, row["variant"], key).values())
            if title not in row or not values:
                continue
            if len(values) == 1:
                assert f"({NOT_TESTED})" in row[title]
                _close(row[title], [values[0]])
            elif len(set(values)) == 1:
                assert row[title].endswith("(every seed)")
                _close(row[title], [values[0]])
            else:
                _close(row[title], list(_t(values)))
            checked += 1
    diffs = tables["Variant minus reference, mean over seeds [95 % CI], and the verdict."]
    for row in diffs:
        for title, key in TITLES.items():
            a, b = _per_seed(saved, ref, key), _per_seed(saved, row["variant"], key)
            d = [b[s] - a[s] for s in a if s in b]
            if title not in row or not d:
                continue
            _check_difference(row[title], d)
            checked += 1
    boot_title = next((t for t in tables if "resamples of" in t), None)
    for row in tables[boot_title] if boot_title else []:
        for title, key in TITLES.items():
            if (key not in FIELDS and not key.startswith("cloud_")) or title not in row:
                continue
            if key in FIELDS:
                a = _per_view(saved, ref, FIELDS[key], "all")
                b = _per_view(saved, row["variant"], FIELDS[key], "all")
            else:
                a = _per_scan(saved, ref, key.removeprefix("cloud_"))
                b = _per_scan(saved, row["variant"], key.removeprefix("cloud_"))
            units = sorted({u for r in saved["runs"] for u in _units(r, key in FIELDS)})
            seeds = [s for s in a if s in b]
            A = np.array([[_nan(a[s].get(u)) for u in units] for s in seeds])
            B = np.array([[_nan(b[s].get(u)) for u in units] for s in seeds])
            if not np.isfinite(B - A).any():
                assert row[title] == "-"
                continue
            est, low, high = _bootstrap(A, B, resamples, seed, 0 if key in FIELDS else 1)
            _close(row[title], [est, low, high])
            assert row[title].endswith(_verdict(low, high)), row[title]
            checked += 1
    # phenomenon regions: the paired differences over seeds of each depth metric
    for title, rows in tables.items():
        match = re.match(r"(.+), paired difference over seeds against", title)
        if not match:
            continue
        key = TITLES[match.group(1)]
        for row in rows:
            for region, cell in row.items():
                if region == "variant" or cell == "-":
                    continue
                qa = _per_view(saved, ref, FIELDS[key], region)
                qb = _per_view(saved, row["variant"], FIELDS[key], region)

                def mean(views: dict) -> float:
                    xs = [x for x in views.values() if x is not None]
                    return statistics.fmean(xs)

                _check_difference(cell, [mean(qb[s]) - mean(qa[s]) for s in qa if s in qb])
                checked += 1
    return checked


# ---------------------------------------------------------------- the tests


def test_report_intervals_match_an_independent_computation(serial: Path) -> None:
    checked = check_report(serial)
    assert checked > 40
    report = (serial / "report.md").read_text()
    assert "## Phenomenon regions" in report and "textureless" in report
    assert "df = n − 1" in report and "No multiple-comparison correction" in report
    saved = json.loads((serial / "results.json").read_text())
    views = saved["runs"][0]["views"]
    assert len(views) == 3 and set(views[0]["regions"]) == {"all", "textureless", "occlusion"}
    assert saved["statistics_settings"]["resamples"] == 2000
    assert saved["environment"]["torch"] and saved["configs"]["plain_fpn"]["model"]


def test_identical_variants_show_no_detectable_difference(serial: Path) -> None:
    saved = json.loads((serial / "results.json").read_text())
    for table in ("paired_seeds", "paired_bootstrap"):
        cells = saved["statistics"][table]["same"]
        assert len(cells) > 10
        for q, cell in cells.items():
            if "seconds" in q:  # wall times: measured, not computed
                assert cell["verdict"] in ("", NOT_TESTED), (table, q)
                continue
            assert cell["estimate"] == 0.0, (table, q)
            if cell["n"] >= 2:
                assert cell["verdict"] in (NO_DIFFERENCE, ""), (table, q)
            else:
                assert cell["verdict"] == NOT_TESTED
        assert cells["test_ade@textureless"]["verdict"] == NO_DIFFERENCE
    summary = (serial / "report.md").read_text().split("## Mean")[0]
    line = next(x for x in summary.splitlines() if x.startswith("- `same`"))
    assert "better" not in line and "worse" not in line
    assert "no detectable difference in the" in line


def test_report_only_reproduces_the_report(serial: Path, tmp_path: Path) -> None:
    copy = tmp_path / "copy"
    copy.mkdir()
    shutil.copy(serial / "results.json", copy / "results.json")
    assert cli(["compare", "--report-only", str(copy)]) == 0
    assert (copy / "report.md").read_text() == (serial / "report.md").read_text()
    assert (copy / "results.csv").read_text() == (serial / "results.csv").read_text()
    assert (copy / "plots" / "metrics.png").stat().st_size > 1000
    assert (copy / "plots" / "differences.png").stat().st_size > 1000
    assert sorted(p.name for p in copy.iterdir()) == [
        "plots",
        "report.md",
        "results.csv",
        "results.json",
    ]
    assert cli(["compare", "--report-only", str(copy), "--data", "x"]) == 2
    assert cli(["compare", "--report-only", str(tmp_path / "none")]) == 2


def test_one_seed_is_not_tested(serial: Path, tmp_path: Path) -> None:
    saved = json.loads((serial / "results.json").read_text())
    saved["seeds"] = [0]
    saved["runs"] = [r for r in saved["runs"] if r["seed"] == 0]
    (tmp_path / "results.json").write_text(json.dumps(saved))
    result = rewrite_report(tmp_path)
    report = result.report.read_text()
    assert check_report(tmp_path) > 10
    summary = report.split("## Mean")[0]
    assert "paired over seeds, not tested (one seed)" in summary
    assert "With one seed the differences over seeds are not tested" in summary
    means = _tables(report)["## Mean [95 % CI] over seeds"]
    assert all("[" not in row["depth ade"] for row in means)
    assert "ci_low" not in (tmp_path / "results.csv").read_text()


@pytest.mark.slow
def test_jobs_2_gives_the_numbers_of_a_serial_run(
    serial: Path, data_dir: Path, tmp_path: Path
) -> None:
    spec = _write_spec(tmp_path, {"plain_fpn": [FPN]})
    out = tmp_path / "out"
    args = ["compare", str(spec), "--data", str(data_dir), "--out", str(out), "--quiet"]
    assert cli([*args, "--jobs", "2"]) == 0
    ours = json.loads((out / "results.json").read_text())
    theirs = json.loads((serial / "results.json").read_text())
    assert ours["environment"]["jobs"] == 2
    runs = {r["seed"]: r for r in theirs["runs"] if r["variant"] == "plain_fpn"}
    assert sorted(r["seed"] for r in ours["runs"]) == [0, 1]
    for r in ours["runs"]:
        mine, serial_run = dict(r["metrics"]), dict(runs[r["seed"]]["metrics"])
        for timing in ("train_seconds", "test_seconds_per_view"):
            mine.pop(timing), serial_run.pop(timing)
        assert mine == serial_run
        assert r["views"] == runs[r["seed"]]["views"] and r["curve"] == runs[r["seed"]]["curve"]
    assert cli([*args, "--jobs", "0"]) == 2


# ---------------------------------------------------------------- without training


def test_t_interval_and_verdicts_by_hand() -> None:
    i = t_interval([1.0, 2.0, 3.0])
    assert i.estimate == 2.0 and i.n == 3
    assert i.high - 2.0 == pytest.approx(4.303 * 1.0 / math.sqrt(3), abs=1e-3)
    assert not t_interval([5.0]).tested and t_interval([5.0]).estimate == 5.0
    assert math.isnan(t_interval([math.nan]).estimate)
    zero = t_interval([0.0, 0.0, 0.0])
    assert (zero.low, zero.high) == (0.0, 0.0) and verdict(zero, "lower") == NO_DIFFERENCE
    lower = t_interval([-1.0, -1.2, -0.9])
    assert verdict(lower, "lower") == "better" and verdict(lower, "higher") == "worse"
    assert verdict(t_interval([-1.0]), "lower") == NOT_TESTED
    assert verdict(t_interval([-1.0, 1.0]), "lower") == NO_DIFFERENCE
    assert verdict(lower, None) == ""
    with pytest.raises(ValueError, match="direction"):
        verdict(lower, "up")


def test_paired_bootstrap_by_hand() -> None:
    ref = np.array([[1.0, 2.0, 3.0, 4.0], [1.5, 2.5, np.nan, 4.5]])
    same = paired_bootstrap(ref, ref.copy(), bootstrap_weights(4, 500, 0, 0))
    assert (same.estimate, same.low, same.high) == (0.0, 0.0, 0.0)
    assert verdict(same, "lower") == NO_DIFFERENCE
    other = ref + np.array([[-0.5, -1.0, -0.2, -0.1]])
    boot = paired_bootstrap(ref, other, bootstrap_weights(4, 500, 3, 0))
    est, low, high = _bootstrap(ref, other, 500, 3, 0)
    assert boot.estimate == pytest.approx(est) and boot.n == 4
    assert (boot.low, boot.high) == pytest.approx((low, high))
    assert verdict(boot, "lower") == "better"
    one = paired_bootstrap(ref[:, :1], other[:, :1], bootstrap_weights(1, 10, 0, 0))
    assert not one.tested and verdict(one, "lower") == NOT_TESTED


def _record(seeds: dict[str, list[float]], scans: dict[str, list[list[float]]]) -> dict:
    """A results.json with given per-seed overall errors and per-scan cloud numbers."""
    runs = []
    for variant, values in seeds.items():
        for seed, value in enumerate(values):
            per_scan = scans[variant][seed]
            runs.append(
                {
                    "format": 2,
                    "variant": variant,
                    "seed": seed,
                    "metrics": {
                        "final_train_loss": value,
                        "cloud_overall": statistics.fmean(per_scan),
                    },
                    "curve": [[1, value]],
                    "views": [],
                    "scans": [
                        {"scan": f"scan{k}", "metrics": {"overall": x}}
                        for k, x in enumerate(per_scan)
                    ],
                }
            )
    return {
        "format": 2,
        "name": "hand",
        "base": "icg_mvsnet",
        "seeds": [0, 1, 2],
        "variants": [{"name": v, "overrides": []} for v in seeds],
        "statistics_settings": {"confidence": 0.95, "resamples": 1000, "bootstrap_seed": 7},
        "runs": runs,
    }


def test_report_from_a_hand_made_results_file(tmp_path: Path) -> None:
    saved = _record(
        {"ref": [1.0, 1.2, 1.1], "lower": [0.8, 0.95, 0.9], "noisy": [0.5, 1.6, 1.3]},
        {
            "ref": [[2.0, 3.0, 4.0]] * 3,
            "lower": [[1.9, 2.8, 3.9]] * 3,
            "noisy": [[2.5, 2.0, 4.4], [1.5, 3.5, 3.8], [2.2, 3.1, 4.6]],
        },
    )
    (tmp_path / "results.json").write_text(json.dumps(saved))
    report = rewrite_report(tmp_path).report.read_text()
    assert check_report(tmp_path) >= 8
    diffs = _tables(report)["Variant minus reference, mean over seeds [95 % CI], and the verdict."]
    lower = next(r for r in diffs if r["variant"] == "lower")
    # d = -0.2, -0.25, -0.2: mean -0.2167, s = 0.02887, 4.303 * s / sqrt(3) = 0.0717
    _close(lower["train loss"], [-0.2167, -0.2884, -0.1450])
    assert lower["train loss"].endswith("better")
    noisy = next(r for r in diffs if r["variant"] == "noisy")
    assert noisy["train loss"].endswith(NO_DIFFERENCE)
    # every seed gives the same cloud difference: the interval is that difference
    assert lower["overall"].startswith("-0.133 [-0.133, -0.133] better")
    tables = _tables(report)
    boot = tables[next(t for t in tables if "resamples of 3 test scans" in t)]
    cell = next(r for r in boot if r["variant"] == "lower")["overall"]
    ref = np.array([[2.0, 3.0, 4.0]] * 3)
    est, low, high = _bootstrap(ref, np.array([[1.9, 2.8, 3.9]] * 3), 1000, 7, 1)
    _close(cell, [est, low, high])
    summary = report.split("## Mean")[0]
    assert "`lower`: paired over seeds, better in train loss (all pixels" not in summary
    assert "`lower`: paired over seeds, better in train loss" in summary
    assert "`noisy`: paired over seeds, no detectable difference" in summary


def test_results_file_errors_name_the_field(tmp_path: Path) -> None:
    saved = _record({"ref": [1.0]}, {"ref": [[1.0]]})
    saved["runs"][0]["metrics"]["final_train_loss"] = "high"
    (tmp_path / "results.json").write_text(json.dumps(saved))
    with pytest.raises(ConfigError, match=r"results.json.runs\[0\].metrics.final_train_loss"):
        rewrite_report(tmp_path)
    saved["statistics_settings"]["confidence"] = 1.5
    saved["runs"][0]["metrics"]["final_train_loss"] = 1.0
    (tmp_path / "results.json").write_text(json.dumps(saved))
    with pytest.raises(ConfigError, match=r"statistics_settings.confidence: expected a level"):
        rewrite_report(tmp_path)
    saved["format"] = 1
    (tmp_path / "results.json").write_text(json.dumps(saved))
    with pytest.raises(ConfigError, match="format 1, expected 2"):
        rewrite_report(tmp_path)


def test_specs_load_by_registered_name_and_path_wins(tmp_path: Path, monkeypatch) -> None:
    assert ComparisonSpec.load("icg_modules").name == "icg_modules"
    monkeypatch.chdir(tmp_path)
    _write_spec(tmp_path, {"a": []})
    (tmp_path / "spec.yaml").rename(tmp_path / "icg_modules")
    assert ComparisonSpec.load("icg_modules").name == "stats"
    with pytest.raises(ConfigError, match="no such file, and unknown comparison 'icg_modles'"):
        ComparisonSpec.load("icg_modles")


def test_a_result_without_per_view_numbers_is_evaluated_again(
    serial: Path, data_dir: Path, tmp_path: Path
) -> None:
    folder = tmp_path / "out" / "icg" / "seed0"
    shutil.copytree(serial / "icg" / "seed0", folder)
    stored = json.loads((folder / "result.json").read_text())
    old = {k: v for k, v in stored.items() if k not in ("format", "views", "scans")}
    old["metrics"] = {k: v for k, v in old["metrics"].items() if "@" not in k}
    (folder / "result.json").write_text(json.dumps(old))
    spec = ComparisonSpec.load(serial.parent / "spec.yaml")
    seen: list[str] = []
    data = ComparisonData.from_synthetic(data_dir)
    again = run_one(spec, "icg", 0, data, tmp_path / "out", progress=False, log=seen.append)
    assert any("evaluating again" in m for m in seen) and not any("training" in m for m in seen)
    assert again.to_dict()["views"] == stored["views"]
    assert again.metrics["train_seconds"] == stored["metrics"]["train_seconds"]
    assert json.loads((folder / "result.json").read_text())["format"] == 2
