"""The core commands, through the installed ``mvskit`` entry point."""

from __future__ import annotations

import contextlib
import io
import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

import mvskit
from mvskit.cli import main
from mvskit.network.checkpoint import load_checkpoint
from mvskit.profiling.flops import count_flops
from mvskit.profiling.forward import bench_batch
from tests.parity.conftest import fixture_dir

MVSKIT = str(Path(sys.executable).with_name("mvskit"))


def run(*args: str, ok: bool = True) -> subprocess.CompletedProcess[str]:
    """Runs ``mvskit ARGS`` in this process (the same ``main`` the entry point calls)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(args))
    proc = subprocess.CompletedProcess(["mvskit", *args], code, out.getvalue(), err.getvalue())
    if ok:
        assert proc.returncode == 0, proc.stderr
    return proc


def test_installed_entry_point_runs() -> None:
    proc = subprocess.run([MVSKIT, "plugins"], capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    assert "mvskit-icg" in proc.stdout


def test_plugins_lists_distributions_and_versions() -> None:
    out = run("plugins").stdout
    for text in ("core", "mvskit-icg", "mvskit-baselines", "loaded"):
        assert text in out
    data = json.loads(run("plugins", "--json").stdout)
    assert {p["distribution"] for p in data} >= {"mvskit", "mvskit-icg", "mvskit-baselines"}


def test_closed_pipe_ends_output_quietly() -> None:
    """``mvskit components --schema | head -1``: no traceback when the reader leaves."""
    proc = subprocess.Popen(
        [MVSKIT, "components", "--schema"], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # before the child has imported torch, so its first write fails
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141
    assert "Traceback" not in err and "BrokenPipe" not in err, err


def test_components_by_kind_with_schema() -> None:
    out = run("components", "--kind", "cost_aggregator").stdout
    assert "icg.cva" in out and "mvskit-icg" in out and "mvskit.reg2d" not in out
    data = json.loads(run("components", "--json").stdout)
    cva = next(c for c in data if c["name"] == "icg.cva")
    assert cva["distribution"] == "mvskit-icg"
    assert "share_branches" in cva["settings"] and "schema" not in cva
    full = json.loads(run("components", "--kind", "cost_aggregator", "--schema").stdout)
    cva = next(c for c in full if c["name"] == "icg.cva")
    assert "share_branches" in cva["schema"]["properties"]
    assert cva["settings"]["share_branches"] == cva["schema"]["properties"]["share_branches"].get(
        "default"
    )


def test_config_show_resolves_overrides(tmp_path: Path) -> None:
    out = run("config", "show", "icg_mvsnet", "--set", "model.aggregator.temperature=1.5").stdout
    data = yaml.safe_load(out)
    assert data["model"]["aggregator"]["temperature"] == 1.5
    assert data["model"]["feature"]["type"] == "icg.ivf_fpn"
    child = tmp_path / "mine.yaml"
    child.write_text("base: icg_mvsnet\nmodel:\n  feature: {type: mvskit.fpn}\n")
    shown = yaml.safe_load(run("config", "show", str(child)).stdout)
    assert shown["model"]["feature"] == {"type": "mvskit.fpn", "base_channels": 8}


def test_config_errors_are_one_line_messages() -> None:
    proc = run("config", "show", "icg_mvsnet", "--set", "model.aggregator.groupz=2", ok=False)
    assert proc.returncode == 2
    assert "unknown setting 'groupz'" in proc.stderr and "Traceback" not in proc.stderr


def test_convert_official_checkpoint(tmp_path: Path) -> None:
    src = fixture_dir("icg_mvsnet") / "checkpoint.pth"
    out = tmp_path / "icg.ckpt"
    proc = run("convert", "--from", "icg-official", str(src), str(out))
    assert f"wrote {out}" in proc.stdout
    data = load_checkpoint(out)
    assert data["meta"]["converted_from"] == "icg-official"
    assert len(data["model"]) == 441
    listed = run("convert", "--list").stdout
    assert "icg-official" in listed


def test_convert_rejects_garbage(tmp_path: Path) -> None:
    bad = tmp_path / "bad.pth"
    bad.write_text("hello")
    proc = run("convert", "--from", "icg-official", str(bad), str(tmp_path / "o.ckpt"), ok=False)
    assert proc.returncode == 4 and "bad.pth is not a PyTorch checkpoint" in proc.stderr
    assert not (tmp_path / "o.ckpt").exists()


@pytest.mark.slow
def test_bench_reports_time_memory_parameters(tmp_path: Path) -> None:
    report = tmp_path / "bench.json"
    out = run(
        "bench",
        "icg_mvsnet",
        "--size",
        "64x64",
        "--views",
        "3",
        "--warmup",
        "0",
        "--repeats",
        "1",
        "--huge-pages",
        "off",
        "on",
        "--json",
        str(report),
    ).stdout
    assert "1,471,054" in out and "peak MiB" in out and "huge pages" in out
    data = json.loads(report.read_text())
    assert [row["huge_pages"] for row in data] == [False, True]
    for row in data:
        assert row["parameters"] == 1471054 and row["threads"] == 1
        assert row["peak_rss_mib"] > row["rss_before_mib"] > 0


def test_bench_counts_the_flops_of_a_forward(tmp_path: Path) -> None:
    """``--flops``: the count of one forward (the same as in this process) and its rate."""
    report = tmp_path / "bench.json"
    args = ("--size", "64x64", "--views", "3", "--warmup", "0", "--repeats", "1")
    out = run("bench", "mvster", *args, "--flops", "--json", str(report)).stdout
    assert "GFLOP/s" in out and "of peak" in out
    (row,) = json.loads(report.read_text())
    want = count_flops(mvskit.build_network("mvster"), bench_batch((64, 64), 3))
    assert row["flops"] == want > 0


def test_bench_refuses_what_it_cannot_measure(tmp_path: Path) -> None:
    proc = run("bench", "net.ckpt", "--set", "model.head=soft_argmax", ok=False)
    assert proc.returncode == 2 and "--set applies to configs" in proc.stderr
    proc = run("bench", "icg_mvsnet", "--repeats", "0", ok=False)
    assert proc.returncode == 2 and "--repeats 0: must be at least 1" in proc.stderr
    proc = run("bench", "icg_mvsnet", "--views", "1", ok=False)
    assert proc.returncode == 2 and "--views 1: must be at least 2" in proc.stderr
