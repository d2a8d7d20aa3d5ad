"""``mvskit eval depth|dtu|tnt`` through the installed entry point."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from mvskit.evaluation import depth_metrics
from mvskit.evaluation.dtu import dtu_eval
from mvskit.io import write_mask, write_pfm
from mvskit.io.ply import write_ply


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    exe = Path(sys.executable).with_name("mvskit")
    cmd = [str(exe)] if exe.is_file() else [sys.executable, "-m", "mvskit.cli"]
    return subprocess.run([*cmd, *args], capture_output=True, text=True, timeout=300)


def test_eval_depth_and_dtu(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    gt = (500 + 50 * rng.random((3, 12, 16))).astype(np.float32)
    pred = (gt + rng.normal(scale=3.0, size=gt.shape)).astype(np.float32)
    mask = rng.random(gt.shape) > 0.2
    for v in range(3):  # DTU-style names on the ground-truth side
        write_pfm(tmp_path / "pred" / f"{v:08d}.pfm", pred[v])
        write_pfm(tmp_path / "gt" / f"depth_map_{v:04d}.pfm", gt[v])
        write_mask(tmp_path / "mask" / f"depth_visual_{v:04d}.png", mask[v])
    res = run_cli(
        "eval",
        "depth",
        str(tmp_path / "pred"),
        "--gt",
        str(tmp_path / "gt"),
        "--mask",
        str(tmp_path / "mask"),
        "--json",
        str(tmp_path / "d.json"),
    )
    assert res.returncode == 0, res.stderr
    got = json.loads((tmp_path / "d.json").read_text())["mean"]
    want = depth_metrics(torch.from_numpy(pred), torch.from_numpy(gt), torch.from_numpy(mask))
    assert got == pytest.approx(want)
    assert "tde_16" in res.stdout

    cloud = rng.random((3000, 3)) * [40, 40, 2]
    write_ply(tmp_path / "root" / "Points" / "stl" / "stl003_total.ply", cloud)
    pred_cloud = cloud[:2000] + rng.normal(scale=0.3, size=(2000, 3))
    write_ply(tmp_path / "mvsnet003.ply", pred_cloud)
    res = run_cli(
        "eval",
        "dtu",
        str(tmp_path / "mvsnet003.ply"),
        "--gt-root",
        str(tmp_path / "root"),
        "--json",
        str(tmp_path / "t.json"),
    )
    assert res.returncode == 0, res.stderr
    scan = json.loads((tmp_path / "t.json").read_text())["scans"][0]
    want_r = dtu_eval(pred_cloud.astype(np.float32), cloud.astype(np.float32))
    assert scan["overall"] == pytest.approx(want_r.overall) and scan["name"] == "003"
    res = run_cli("eval", "dtu", str(tmp_path / "mvsnet003.ply"))
    assert res.returncode == 2 and "--gt-root" in res.stderr


def test_eval_tnt(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    xy = rng.random((8000, 2)) * 2 - 1
    gt = np.c_[xy, 0.05 * np.sin(4 * xy[:, 0])]
    scene = tmp_path / "Barn"
    write_ply(scene / "Barn.ply", gt)
    write_ply(tmp_path / "recon.ply", gt[:5000] + rng.normal(scale=0.001, size=(5000, 3)))
    res = run_cli(
        "eval",
        "tnt",
        str(tmp_path / "recon.ply"),
        "--scene-dir",
        str(scene),
        "--json",
        str(tmp_path / "r.json"),
    )
    assert res.returncode == 0, res.stderr
    data = json.loads((tmp_path / "r.json").read_text())
    assert data["threshold"] == 0.01 and data["precision"] > 0.99
    assert "F-score" in res.stdout
    res = run_cli("eval", "tnt", str(tmp_path / "recon.ply"), "--scene-dir", str(tmp_path / "X"))
    assert res.returncode == 3 and "X.ply" in res.stderr


@pytest.mark.parametrize(
    "extra, message",
    [
        (["b.ply", "--gt-root", "root", "--scan", "1"], "--scan names one scan"),
        (["--gt-root", "root", "--obs-mask", "ObsMask1_10.mat"], "go with --gt"),
        (["--gt-root", "root", "--plane", "Plane1.mat"], "go with --gt"),
    ],
)
def test_eval_dtu_refuses_options_it_would_ignore(
    extra: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from mvskit.cli import main

    assert main(["eval", "dtu", "a.ply", *extra]) == 2
    assert message in capsys.readouterr().err


def test_eval_tnt_refuses_a_transform_and_a_trajectory(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from mvskit.cli import main

    args = ["eval", "tnt", "r.ply", "--scene-dir", "Barn", "--transform", "T.txt", "--traj", "t"]
    assert main(args) == 2
    assert "not both" in capsys.readouterr().err
