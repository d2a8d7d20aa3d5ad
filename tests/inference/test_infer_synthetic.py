"""``mvskit infer`` on a synthetic scene whose size is not a multiple of the network's:
outputs at the input size, readable by the MVSNet-format readers, viewable previews."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from mvskit import CascadeMVSNet, load_config, save_network
from mvskit.cli import main
from mvskit.io import read_cam, read_image, read_pair, read_pfm


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("infer")
    options = "--scenes 1 --views 3 --size 70x90 --seed 2 --lights 1 --quiet"
    assert main(["synth", str(root / "data"), *options.split()]) == 0
    torch.manual_seed(0)
    ckpt = root / "random.ckpt"
    save_network(CascadeMVSNet(load_config("icg_mvsnet")), ckpt)
    return root / "data" / "mvs", ckpt


def _infer(data: Path, ckpt: Path, out: Path, *extra: str) -> None:
    argv = ["infer", str(ckpt), "--data", str(data), "--out", str(out), "--num-views", "3"]
    assert main([*argv, "--no-progress", "--num-workers", "0", *extra]) == 0


def test_outputs_read_back_at_the_input_size(scene, tmp_path: Path, capsys) -> None:
    data, ckpt = scene
    out = tmp_path / "out"
    _infer(data, ckpt, out, "--batch-size", "2")
    printed = capsys.readouterr().out
    assert "wrote 3 views of 1 scan(s)" in printed and "depth errors: ade" in printed
    scan = data / "scan1"
    pairs = read_pair(scan / "pair.txt")
    assert read_pair(out / "scan1" / "pair.txt") == pairs
    for ref, _sources in pairs:
        name = f"{ref:08d}"
        depth = read_pfm(out / "scan1" / "depth_est" / f"{name}.pfm")
        conf = read_pfm(out / "scan1" / "confidence" / f"{name}.pfm")
        assert depth.shape == conf.shape == (70, 90) and depth.dtype == np.float32
        assert np.isfinite(depth).all() and (depth > 0).all()
        assert ((conf > 0) & (conf <= 1)).all()
        cam, src = (
            read_cam(out / "scan1" / "cams" / f"{name}_cam.txt"),
            read_cam(scan / "cams" / f"{name}_cam.txt"),
        )
        np.testing.assert_array_equal(cam.K, src.K)
        np.testing.assert_array_equal(cam.cam_from_world, src.cam_from_world)
        lo, hi = cam.depth_min, cam.depth_max
        assert lo == pytest.approx(src.depth_min) and hi > lo
        assert read_image(out / "scan1" / "images" / f"{name}.jpg").shape == (70, 90, 3)
        for kind in ("depth", "confidence"):
            with Image.open(out / "scan1" / "previews" / f"{name}_{kind}.png") as im:
                assert (im.format, im.mode, im.size) == ("PNG", "RGB", (90, 70))
        with Image.open(out / "scan1" / "previews" / f"{name}_sheet.png") as im:
            assert im.format == "PNG" and im.width > 5 * 90 and im.height > 70


def test_product_confidence_is_below_the_last_stage(scene, tmp_path: Path) -> None:
    data, ckpt = scene
    _infer(data, ckpt, tmp_path / "last", "--no-previews")
    _infer(data, ckpt, tmp_path / "product", "--no-previews", "--confidence", "product")
    last = read_pfm(tmp_path / "last" / "scan1" / "confidence" / "00000000.pfm")
    product = read_pfm(tmp_path / "product" / "scan1" / "confidence" / "00000000.pfm")
    assert (product <= last + 1e-6).all() and (product < last).any()
    assert not (tmp_path / "last" / "scan1" / "previews").exists()
    np.testing.assert_array_equal(
        read_pfm(tmp_path / "last" / "scan1" / "depth_est" / "00000000.pfm"),
        read_pfm(tmp_path / "product" / "scan1" / "depth_est" / "00000000.pfm"),
    )
