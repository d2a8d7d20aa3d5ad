"""Module-swap comparisons on a tiny synthetic dataset."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import yaml

from mvskit.compare import ComparisonData, ComparisonSpec, markdown_table, run_comparison
from mvskit.kernel.config import ConfigError
from mvskit.synth import generate
from tests.compare.common import TINY


@pytest.fixture(scope="module")
def synth(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("cmp") / "data"
    generate(root, scenes=2, views=3, size=(64, 64), seed=1, lights=1, progress=False)
    return root


def _spec(tmp_path: Path, **extra) -> ComparisonSpec:
    data = {
        "name": "tiny",
        "base": "icg_mvsnet",
        "set": TINY,
        "variants": {"icg": [], "plain_fpn": ["model.feature.type=mvskit.fpn"]},
        "bench": {"enabled": False},
        **extra,
    }
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump(data))
    return ComparisonSpec.load(path)


def test_comparison_writes_tables_and_plots(synth: Path, tmp_path: Path) -> None:
    spec = _spec(tmp_path)
    data = ComparisonData.from_synthetic(synth)
    result = run_comparison(spec, data, tmp_path / "out", progress=False, log=lambda m: None)
    assert [r["variant"] for r in result.rows] == ["icg", "plain_fpn", "icg_untrained"]
    icg, plain, init = result.rows
    assert icg["parameters"] == 1471054 and plain["parameters"] < icg["parameters"]
    assert icg["steps"] == plain["steps"] == 2 and init["steps"] == 0
    assert init["parameters"] == icg["parameters"] and "final_train_loss" not in init
    for row in result.rows:
        assert row["test_ade"] > 0 and 0 <= row["test_tde_8"] <= 100
    report = result.report.read_text()
    assert "| icg |" in report and "model.feature.type=mvskit.fpn" in report
    assert "(resolved settings that differ: model.feature.type" in report
    assert (tmp_path / "out" / "plots" / "loss.png").stat().st_size > 1000
    with (tmp_path / "out" / "results.csv").open() as fh:
        assert [r["variant"] for r in csv.DictReader(fh)] == ["icg", "plain_fpn", "icg_untrained"]
    saved = json.loads((tmp_path / "out" / "results.json").read_text())
    assert len(saved["runs"]) == 3 and saved["runs"][0]["curve"]
    # a second run into the same folder reuses the finished runs
    seen: list[str] = []
    again = run_comparison(spec, data, tmp_path / "out", progress=False, log=seen.append)
    assert any("reusing" in m for m in seen) and again.rows == result.rows


def test_variants_may_not_change_training(tmp_path: Path) -> None:
    spec = _spec(tmp_path, variants={"a": [], "b": ["train.max_steps=99"]})
    with pytest.raises(ConfigError, match=r"variant 'b' changes train.max_steps=99"):
        spec.variant_config("b", 0)


def test_bad_override_names_the_variant(tmp_path: Path) -> None:
    spec = _spec(tmp_path, variants={"a": [], "b": ["model.aggregator.type=icg.nope"]})
    with pytest.raises(ConfigError, match=r"variant 'b'.*Did you mean: icg.cva"):
        spec.variant_config("b", 0)


def test_spec_errors_name_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nbase: icg_mvsnet\nvariants: {}\nbogus: 1\n")
    with pytest.raises(ConfigError, match="bad.yaml: .*bogus"):
        ComparisonSpec.load(bad)


def test_markdown_table_shows_intervals_or_not_tested() -> None:
    rows = [
        {"variant": "a", "seeds": 1, "test_ade": 10.0},
        {
            "variant": "b",
            "seeds": 3,
            "test_ade": 8.0,
            "test_ade_ci_low": 7.5,
            "test_ade_ci_high": 8.5,
        },
        {
            "variant": "c",
            "seeds": 3,
            "test_ade": 8.0,
            "test_ade_ci_low": 8.0,
            "test_ade_ci_high": 8.0,
        },
    ]
    table = markdown_table(rows)
    assert "| a | 1 | 10.00 (not tested) |" in table
    assert "| b | 3 | 8.00 [7.50, 8.50] |" in table
    assert "| c | 3 | 8.00 (every seed) |" in table


def test_shipped_variants_change_only_the_swapped_component() -> None:
    """Settings both components have keep the base's values: a type change must not reset
    them to the new component's defaults (e.g. groups 8 at every stage)."""
    from mvskit.kernel.config import dump_config

    spec = ComparisonSpec.load("icg_modules")  # a registered name
    first = dump_config(spec.variant_config(next(iter(spec.variants)), 0))
    for variant in spec.variants:
        mine = dump_config(spec.variant_config(variant, 0))
        for key in spec.differences(variant):
            if key.endswith(".type"):
                continue
            a, b = first, mine
            for part in key.split("."):
                a, b = (a or {}).get(part), (b or {}).get(part)
            assert a is None or b is None, f"{variant} changes {key}: {a} -> {b}"


def test_updated_spec_is_validated(tmp_path: Path) -> None:
    spec = _spec(tmp_path)
    again = spec.updated(seeds=[3, 4])
    assert again.seeds == [3, 4] and again.source == spec.source
    with pytest.raises(ConfigError, match="seeds must be a non-empty list of distinct"):
        spec.updated(seeds=[0, 0])


def test_results_of_another_config_are_not_reused(synth: Path, tmp_path: Path) -> None:
    from mvskit.compare.runner import run_one

    data = ComparisonData.from_synthetic(synth)
    spec = _spec(tmp_path)
    kwargs = {"progress": False, "log": lambda m: None, "untrained": True}
    first = run_one(spec, "icg", 0, data, tmp_path / "out", **kwargs)
    assert run_one(spec, "icg", 0, data, tmp_path / "out", **kwargs) == first
    edited = spec.updated(set=[*spec.set, "model.head=soft_argmax"])
    with pytest.raises(ConfigError, match=r"another config of icg_untrained .*model.head"):
        run_one(edited, "icg", 0, data, tmp_path / "out", **kwargs)


@pytest.mark.slow
def test_forward_benchmark_has_no_spread_over_seeds(synth: Path, tmp_path: Path) -> None:
    spec = _spec(
        tmp_path, variants={"icg": []}, seeds=[0, 1], untrained=False, bench={"repeats": 1}
    )
    data = ComparisonData.from_synthetic(synth)
    result = run_comparison(spec, data, tmp_path / "out", progress=False, log=lambda m: None)
    (row,) = result.rows
    assert row["forward_seconds"] > 0 and "forward_seconds_std" not in row
    assert "test_ade_std" in row  # what was measured per seed still has its spread
    assert ["forward_seconds" in r.metrics for r in result.runs] == [True, False]


def test_point_clouds_are_fused_and_scored(synth: Path, tmp_path: Path) -> None:
    from mvskit.compare.runner import run_one

    data = ComparisonData.from_synthetic(synth)
    assert data.clouds
    spec = _spec(tmp_path, fuser={"type": "mvskit.dynamic_dtu", "conf": 0.0})
    seen: list[str] = []
    result = run_one(
        spec, "icg", 0, data, tmp_path / "out", progress=False, log=seen.append, untrained=True
    )
    plys = sorted(
        p.name for p in (tmp_path / "out" / "icg_untrained" / "seed0" / "clouds").iterdir()
    )
    assert plys == sorted(f"{s}.ply" for s in data.clouds)
    assert "cloud_points" in result.metrics or any("kept no points" in m for m in seen)
