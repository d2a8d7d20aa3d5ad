"""``mvskit sfm`` on rendered synthetic views with the cameras withheld.

The images of a synthetic scan (``mvskit.synth``: textured, ray-cast, exact cameras) go
through structure-from-motion alone; the recovered cameras are then aligned to the true
ones by a similarity (rotation from the orientations, scale and translation from the
centres: :func:`mvskit.colmap.align.pose_errors`; the centres of this rig lie on an arc,
nearly on a line, which leaves a centres-only Umeyama fit free to turn about it) and the
errors are bounded. The depth ranges written, scaled to mm, must hold the 1st-99th
percentile of each view's rendered depth.

Setting: 5 views of 240x320 (seed 0), every SfM default but one CPU thread. At 64x80 SIFT
finds too few features; 240x320 is the smallest size where this scene registers every
view with the default thresholds (docs/sfm.md has the measurements over other seeds).
"""

from __future__ import annotations

import json
import re
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from mvskit.cli import main
from mvskit.colmap.align import pose_errors
from mvskit.colmap.sfm import SfmOptions, run_sfm
from mvskit.data import build_dataset, check_dataset
from mvskit.io import read_cam, read_pfm, write_image
from mvskit.synth import SynthDataset, generate
from tests.data.conftest import run_cli

pytest.importorskip("pycolmap", reason="mvskit sfm needs pycolmap (pip install 'mvskit[sfm]')")

SIZE = (240, 320)
VIEWS = 5
SEED = 0
#: bounds on the worst view (measured: 0.29 degrees, 0.014)
MAX_ROTATION_DEG = 1.0
MAX_TRANSLATION_REL = 0.05


@pytest.fixture(scope="module")
def scenes(tmp_path_factory: pytest.TempPathFactory) -> SynthDataset:
    """One scene seen by 5 cameras."""
    return generate(
        tmp_path_factory.mktemp("sfm") / "synth",
        scenes=1,
        views=VIEWS,
        size=SIZE,
        seed=SEED,
        lights=1,
        progress=False,
    )


def _photos(folder: Path, images: list[Path]) -> Path:
    """A folder of bare images: no cameras, no depth, nothing but pixels."""
    folder.mkdir()
    for src in images:
        shutil.copyfile(src, folder / src.name)
    return folder


def test_sfm_recovers_the_withheld_cameras(scenes: SynthDataset, tmp_path: Path) -> None:
    scan = scenes.mvs / "scan1"
    photos = _photos(tmp_path / "photos", sorted((scan / "images").glob("*.png")))
    out = tmp_path / "out"
    start = time.perf_counter()
    proc = run_cli("sfm", str(photos), str(out), "--threads", "1", "--no-progress")
    elapsed = time.perf_counter() - start
    assert proc.returncode == 0, proc.stderr
    report = json.loads((out / "sfm.json").read_text())
    assert report["registered"] == VIEWS and report["unregistered"] == []

    scan_out = out / "photos"
    views = json.loads((scan_out / "views.json").read_text())
    assert [v["name"] for v in views] == [f"{k:08d}.png" for k in range(VIEWS)]
    est = np.stack([read_cam(scan_out / "cams" / f"{v['view']:08d}_cam.txt") for v in views])
    true = np.stack([read_cam(scan / "cams" / f"{k:08d}_cam.txt") for k in range(VIEWS)])
    errors = pose_errors(
        np.stack([c.cam_from_world for c in est]), np.stack([c.cam_from_world for c in true])
    )
    print(
        f"\nsfm on {VIEWS} views of {SIZE[0]}x{SIZE[1]}: {errors.summary()}; bounds: "
        f"{MAX_ROTATION_DEG} deg, {MAX_TRANSLATION_REL}; {report['points']} points, "
        f"reprojection {report['mean_reprojection_error_px']:.3f} px; phases "
        f"{report['seconds']}; command {elapsed:.1f} s"
    )
    assert errors.rotation_deg.max() < MAX_ROTATION_DEG
    assert errors.translation_rel.max() < MAX_TRANSLATION_REL

    for k, cam in enumerate(est):
        depth = read_pfm(scan / "depths" / f"{k:08d}.pfm")
        lo, hi = np.percentile(depth[depth > 0], [1, 99])
        written = (cam.depth_min * errors.scale, cam.depth_max * errors.scale)
        print(f"view {k}: range {written[0]:.1f}-{written[1]:.1f} mm, true {lo:.1f}-{hi:.1f}")
        assert written[0] <= lo and written[1] >= hi, (k, written, (lo, hi))

    dataset = build_dataset("auto", out)
    assert len(dataset) == VIEWS
    assert not [p for p in check_dataset(dataset) if p.severity == "error"]


def test_an_unrelated_image_is_named_and_partial_goes_on(
    scenes: SynthDataset, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    images = sorted((scenes.mvs / "scan1" / "images").glob("*.png"))[:4]
    photos = _photos(tmp_path / "photos", images)
    noise = np.random.default_rng(0).integers(0, 256, size=(*SIZE, 3), dtype=np.uint8)
    write_image(photos / "other.png", noise)  # features everywhere, none that match
    out = tmp_path / "out"
    assert main(["sfm", str(photos), str(out), "--threads", "1", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert "registered 4 of 5 images" in err and "not registered: other.png." in err
    # seeded noise: a few hundred SIFT features at most, none verified with a view
    assert re.search(r"other\.png \(\d+ features, 0 verified pairs\) has fewer than", err)
    assert "--peak-threshold" in err
    assert "--allow-partial" in err
    assert not out.exists()

    report = run_sfm(
        photos, out, SfmOptions(num_threads=1, allow_partial=True), scan="s", progress=False
    )
    assert report.unregistered == ["other.png"]
    assert [v.name for v in report.views] == [p.name for p in images]
    assert (out / "s" / "pair.txt").is_file() and (out / "sfm" / "sparse").is_dir()


def test_reconstruct_from_photos_runs_sfm_then_inference_and_fusion(
    scenes: SynthDataset, tmp_path: Path
) -> None:
    """``mvskit reconstruct --images``: sfm into OUT/colmap, then the whole job on it; a
    second run reuses the sfm result."""
    import torch

    from mvskit import CascadeMVSNet, load_config, save_network

    torch.manual_seed(0)
    ckpt = tmp_path / "net.ckpt"
    save_network(CascadeMVSNet(load_config("mvster", ["model.feature.base_channels=4"])), ckpt)
    photos = _photos(tmp_path / "photos", sorted((scenes.mvs / "scan1" / "images").glob("*.png")))
    out = tmp_path / "out"
    args = [str(ckpt), "--images", str(photos), "--out", str(out), "--threads", "1"]
    args += ["--num-views", "3", "--no-progress", "--no-previews", "--no-eval"]
    proc = run_cli("reconstruct", *args)
    assert proc.returncode == 0, proc.stderr
    assert "sfm: registered 5 of 5 images" in proc.stdout
    assert (out / "colmap" / "sfm.json").is_file() and (out / "photos" / "pair.txt").is_file()
    summary = json.loads((out / "reconstruct.json").read_text())
    assert [s["scan"] for s in summary["scans"]] == ["photos"]
    assert (out / "plys" / "photos.ply").is_file()
    again = run_cli("reconstruct", *args, "--overwrite")
    assert again.returncode == 0, again.stderr
    assert "sfm: reusing" in again.stdout
