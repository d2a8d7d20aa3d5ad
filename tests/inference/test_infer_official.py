"""``mvskit infer`` with a converted official checkpoint reproduces the official test output.

Runs on the ICG fixtures that hold a ``loader_input/`` scan: the checkpoint is converted
with ``mvskit convert --from icg-official``, ``mvskit infer`` reads the scan with the
official loader settings recorded in ``rig.json`` (views, size limits, interval scale),
and the written ``depth_est``/``confidence`` PFMs and camera files are read back with the
MVSNet-format readers and compared with ``outputs.pt`` / ``inputs.pt``. Sizes come from
the files.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from mvskit.cli import main
from mvskit.io import read_cam, read_pair, read_pfm
from tests.parity.conftest import fixture_dir
from tests.parity.official import readme_tolerances, stage_keys


@pytest.mark.parametrize("name", ["icg_mvsnet_trained", "icg_mvsnet"])
def test_infer_with_converted_official_checkpoint(name: str, tmp_path: Path, capsys) -> None:
    folder = fixture_dir(name)
    source = folder / "loader_input"
    if not source.is_dir():
        pytest.skip(f"{folder} has no loader_input/")
    load = lambda f: torch.load(folder / f, map_location="cpu", weights_only=True)  # noqa: E731
    inputs, outputs = load("inputs.pt"), load("outputs.pt")
    loader = json.loads((folder / "rig.json").read_text()).get("loader", {})
    V = inputs["imgs"].shape[1]
    ckpt = tmp_path / "converted.ckpt"
    assert (
        main(["convert", "--from", "icg-official", str(folder / "checkpoint.pth"), str(ckpt)]) == 0
    )
    out = tmp_path / "out"
    args = [
        "infer",
        str(ckpt),
        "--data",
        str(source),
        "--out",
        str(out),
        "--num-views",
        str(V),
        "--option",
        f"interval_scale={loader.get('interval_scale', 1.06)}",
        "--no-progress",
        "--num-workers",
        "0",
    ]
    if "max_h" in loader:
        args += ["--resize", f"official:{loader['max_h']}x{loader['max_w']}"]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "peak memory:" in printed and "GiB resident" in printed

    pairs = read_pair(source / "scan1" / "pair.txt")
    assert read_pair(out / "scan1" / "pair.txt") == pairs
    ref = pairs[0].ref
    depth = torch.from_numpy(read_pfm(out / "scan1" / "depth_est" / f"{ref:08d}.pfm").copy())
    conf = torch.from_numpy(read_pfm(out / "scan1" / "confidence" / f"{ref:08d}.pfm").copy())
    tol = readme_tolerances(folder)
    first = outputs[stage_keys(inputs["proj_matrices"])[0]]["attn_weight"]
    near_uniform = first.max(1).values.mean().item() < 1.5 / first.shape[1]
    bad = tol["depth"].failing(depth, outputs["depth"][0])
    allowed = 0.02 if near_uniform else 0.0  # random weights: WTA near-ties may flip
    assert bad.float().mean().item() <= allowed, f"{bad.sum().item()} depth pixels differ"
    bad = tol["photometric_confidence"].failing(conf, outputs["photometric_confidence"][0])
    assert bad.float().mean().item() <= allowed

    finest = inputs["proj_matrices"][stage_keys(inputs["proj_matrices"])[-1]]
    cam = read_cam(out / "scan1" / "cams" / f"{ref:08d}_cam.txt")
    np.testing.assert_allclose(cam.K, finest[0, 0, 1, :3, :3].numpy(), rtol=1e-6)
    np.testing.assert_allclose(cam.cam_from_world, finest[0, 0, 0].numpy(), rtol=1e-6, atol=1e-4)
    assert cam.depth_min == pytest.approx(float(inputs["depth_values"][0, 0]))
    image = np.asarray(Image.open(out / "scan1" / "images" / f"{ref:08d}.jpg"))
    assert image.shape == (*depth.shape, 3)
    for kind in ("depth", "confidence", "sheet"):
        with Image.open(out / "scan1" / "previews" / f"{ref:08d}_{kind}.png") as im:
            assert im.format == "PNG" and im.mode == "RGB" and im.height >= depth.shape[0]


def test_official_checkpoint_is_refused_with_a_hint(tmp_path: Path, capsys) -> None:
    folder = fixture_dir("icg_mvsnet")
    code = main(
        [
            "infer",
            str(folder / "checkpoint.pth"),
            "--data",
            str(folder / "loader_input"),
            "--out",
            str(tmp_path / "o"),
            "--no-progress",
        ]
    )
    assert code == 4
    err = capsys.readouterr().err
    assert "not an mvskit checkpoint" in err and "mvskit convert --from" in err
    assert not (tmp_path / "o").exists()
