"""End to end on a rendered synthetic scan: fusing exact depth lands on the ground-truth
cloud, and ``mvskit reconstruct`` runs inference, fusion and evaluation."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

import mvskit
from mvskit.cli import main
from mvskit.evaluation import dtu_eval
from mvskit.fusion import DynamicDTUFuser, FusionView
from mvskit.io import find_image, read_cam, read_image, read_pair, read_pfm
from mvskit.io.ply import read_ply
from mvskit.synth import SynthDataset, generate


@pytest.fixture(scope="module")
def synth(tmp_path_factory: pytest.TempPathFactory) -> SynthDataset:
    root = tmp_path_factory.mktemp("synth") / "data"
    return generate(root, scenes=1, views=5, size=(48, 64), seed=0, progress=False)


def _exact_views(scan: Path) -> list[FusionView]:
    pairs = read_pair(scan / "pair.txt")
    ids = [p.ref for p in pairs]
    views = []
    for p in pairs:
        cam = read_cam(scan / "cams" / f"{p.ref:08d}_cam.txt")
        depth = torch.from_numpy(read_pfm(scan / "depths" / f"{p.ref:08d}.pfm").copy())
        image = read_image(find_image(scan / "images", f"{p.ref:08d}"))
        views.append(
            FusionView(
                depth,
                torch.ones_like(depth),
                torch.from_numpy(image.copy()),
                torch.from_numpy(cam.K),
                torch.from_numpy(cam.cam_from_world),
                [ids.index(s) for s in p.sources],
            )
        )
    return views


def test_exact_depth_fuses_onto_the_ground_truth_cloud(synth: SynthDataset) -> None:
    views = _exact_views(synth.mvs / "scan1")
    cloud = DynamicDTUFuser(DynamicDTUFuser.Config(conf=0.5, keep_confident=None)).fuse(views)
    assert len(cloud) > 0.5 * sum(int((v.depth > 0).sum()) for v in views)
    gt = read_ply(synth.cloud("scan1")).xyz
    r = dtu_eval(cloud.xyz.numpy(), gt, downsample=0.2)
    assert r.accuracy < 0.5  # mm: the points lie on the rendered surfaces
    assert r.counts["acc_used"] > 0.99 * r.counts["in_mask"]


def test_reconstruct_runs_inference_fusion_and_evaluation(
    synth: SynthDataset, tmp_path: Path
) -> None:
    ckpt = tmp_path / "net.ckpt"
    torch.manual_seed(0)
    mvskit.save_network(mvskit.build_network("icg_mvsnet"), ckpt)  # untrained weights
    out = tmp_path / "out"
    # untrained depth is not consistent: accept every pixel, to exercise the evaluation
    code = main(
        [
            "reconstruct",
            str(ckpt),
            "--data",
            str(synth.mvs),
            "--out",
            str(out),
            "--fuser",
            "mvskit.pcd",
            "--set",
            "min_views=0",
            "--set",
            "conf=0",
            "--device",
            "cpu",
            "--num-workers",
            "0",
            "--no-previews",
            "--no-progress",
        ]
    )
    assert code == 0
    report = json.loads((out / "reconstruct.json").read_text())
    scan = report["scans"][0]
    ply = read_ply(out / "plys" / "scan1.ply")
    assert scan["fusion"]["points"] == len(ply) == 5 * 48 * 64
    assert scan["evaluation"]["counts"]["pred"] == len(ply)
    ev = scan["evaluation"]
    # untrained depth is far off: scores exist where some distance is below 20 mm
    assert (ev["accuracy"] is not None) == (ev["counts"]["acc_used"] > 0)
    assert (ev["completeness"] is not None) == (ev["counts"]["comp_used"] > 0)
    assert set(report["inference"]["depth_metrics"]) >= {"ade", "tde_1", "tde_16"}
    assert (out / "scan1" / "depth_est" / "00000000.pfm").is_file()
