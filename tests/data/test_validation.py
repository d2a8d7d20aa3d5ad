"""Dataset checks: every bad input is reported, naming its file, across all scans."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mvskit.cli import main
from mvskit.data import build_dataset, check_dataset
from mvskit.io import (
    DataError,
    DatasetError,
    MissingFileError,
    read_cam,
    write_cam,
    write_pair,
    write_pfm,
)
from mvskit.io.errors import raise_problems
from mvskit.synth import SynthDataset
from tests.data.conftest import run_cli


def damage(root: Path) -> dict[str, Path]:
    """Breaks the two synthetic scans in several independent ways."""
    s1, s2 = root / "scan1", root / "scan2"
    bad = {
        "truncated cam": s1 / "cams" / "00000001_cam.txt",
        "singular K": s1 / "cams" / "00000002_cam.txt",
        "missing image": s2 / "images" / "00000003.png",
        "depth size": s2 / "depths" / "00000000.pfm",
        "inverted range": s2 / "cams" / "00000004_cam.txt",
    }
    text = bad["truncated cam"].read_text()
    bad["truncated cam"].write_text(text[: text.index("intrinsic") + 12])
    lines = bad["singular K"].read_text().splitlines()
    lines[7] = "0.0 0.0 " + lines[7].split()[2]
    bad["singular K"].write_text("\n".join(lines) + "\n")
    bad["missing image"].unlink()
    write_pfm(bad["depth size"], np.ones((32, 40), np.float32))
    lines = bad["inverted range"].read_text().splitlines()
    lines[11] = "900 2.5 192 500"
    bad["inverted range"].write_text("\n".join(lines) + "\n")
    pairs = [(0, [1, 2, 7]), (1, [0]), (2, [0]), (3, [0]), (4, [0])]
    write_pair(s1 / "pair.txt", pairs)
    bad["pair"] = s1 / "pair.txt"
    return bad


def test_every_problem_in_every_scan_is_reported(synth_copy: SynthDataset) -> None:
    bad = damage(synth_copy.mvs)
    problems = check_dataset(synth_copy.mvs, kind="mvsnet")
    text = "\n".join(str(p) for p in problems)
    errors = [p for p in problems if p.severity == "error"]
    for what, path in bad.items():
        assert str(path.with_suffix("")) in text, f"{what} not reported:\n{text}"
    assert "view 7 has no image" in text
    assert f"{bad['pair']}:3:" in text  # the pair file line that names view 7
    assert "truncated" in text and "inverted depth range" in text
    assert "mismatched map size: 32x40" in text
    assert len(errors) >= 6
    with pytest.raises(DatasetError) as err:
        raise_problems(problems, synth_copy.mvs)
    assert err.value.problems == problems and "problems found" in str(err.value)


def test_loading_a_bad_sample_names_the_file(synth_copy: SynthDataset) -> None:
    bad = damage(synth_copy.mvs)
    ds = build_dataset("mvsnet", synth_copy.mvs)
    by_ref = {(s.scan, s.pair.ref): i for i, s in enumerate(ds.entries)}
    cases = [
        (("scan1", 1), DataError, bad["truncated cam"]),
        (("scan1", 2), DataError, bad["singular K"]),
        (("scan2", 3), MissingFileError, bad["missing image"]),
        (("scan2", 0), DataError, bad["depth size"]),
        (("scan2", 4), DataError, bad["inverted range"]),
    ]
    for key, error, path in cases:
        with pytest.raises(error) as err:
            ds[by_ref[key]]
        assert str(path) in str(err.value), (key, str(err.value))


def test_camera_to_world_mixup_warns(synth_copy: SynthDataset) -> None:
    scan = synth_copy.mvs / "scan1"
    for v in range(5):
        path = scan / "cams" / f"{v:08d}_cam.txt"
        cam = read_cam(path)
        write_cam(
            path,
            cam.K,
            np.linalg.inv(cam.cam_from_world.astype(np.float64)),
            cam.depth_min,
            cam.depth_interval,
            cam.num_depth,
            cam.depth_max,
        )
    problems = check_dataset(synth_copy.mvs, kind="mvsnet", scans=["scan1"])
    assert problems and all(p.severity == "warning" for p in problems)
    assert "camera-to-world" in str(problems[0])
    assert check_dataset(synth_copy.mvs, kind="mvsnet", scans=["scan2"]) == []


def test_missing_scan_and_pair(synth_copy: SynthDataset) -> None:
    with pytest.raises(MissingFileError, match="scan7"):
        build_dataset("mvsnet", synth_copy.mvs, scans=["scan1", "scan7"])
    with pytest.raises(MissingFileError, match="neither a list file nor a scan"):
        build_dataset("mvsnet", synth_copy.mvs, scans="scan7")
    (synth_copy.mvs / "scan2" / "pair.txt").write_text("2\n0\n")
    problems = check_dataset(synth_copy.mvs, kind="mvsnet", scans=["scan1", "scan2"])
    assert len(problems) == 1 and "truncated pair file" in str(problems[0])


def test_cli_check(synth_copy: SynthDataset, capsys: pytest.CaptureFixture[str]) -> None:
    clean = run_cli("data", "check", str(synth_copy.root))
    assert clean.returncode == 0, clean.stdout + clean.stderr
    assert "mvsnet layout, 2 scans, 10 samples" in clean.stdout
    assert "dtu_train layout" in clean.stdout and "0 errors" in clean.stdout
    bad = damage(synth_copy.mvs)
    assert main(["data", "check", str(synth_copy.mvs)]) == 1
    out = capsys.readouterr().out
    assert bad["missing image"].name in out
    assert "errors" in out and str(bad["inverted range"]) in out


def test_cli_dataset_options(synth: SynthDataset, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["data", "info", str(synth.mvs), "--scans", "scan2", "--num-views", "0"]) == 0
    out = capsys.readouterr().out
    assert "mvsnet layout, 1 scans, 5 samples" in out and "first sample: scan2" in out
    assert main(["data", "check", str(synth.mvs), "--option", "num_views=["]) == 2
    assert "--option 'num_views=[': value is not valid YAML" in capsys.readouterr().err
