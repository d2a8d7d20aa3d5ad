"""COLMAP import: a model written from a synthetic scene round-trips to MVSNet format."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mvskit.colmap.convert import colmap_to_mvs
from mvskit.colmap.model import (
    ColmapCamera,
    ColmapImage,
    ColmapModel,
    ColmapPoint,
    read_model,
    rotmat_to_qvec,
    write_model,
)
from mvskit.data import build_dataset, check_dataset
from mvskit.io import DataError, MissingFileError, read_cam, read_pair, read_pfm
from mvskit.synth import SynthDataset
from tests.data.conftest import run_cli


def synth_to_colmap(
    scan: Path,
    out: Path,
    ext: str = ".txt",
    model: str = "PINHOLE",
    extra: tuple[float, ...] = (),
    step: int = 4,
) -> ColmapModel:
    """A COLMAP model of a synthetic scan: exact cameras (principal point in COLMAP's
    convention, +0.5 px) and surface points sampled from the depth maps, with tracks."""
    cams, depths = [], []
    for path in sorted((scan / "cams").glob("*_cam.txt")):
        lines = path.read_text().splitlines()
        E = np.array([[float(x) for x in lines[r].split()] for r in range(1, 5)])
        K = np.array([[float(x) for x in lines[r].split()] for r in range(7, 10)])
        cams.append((K, E))
        depths.append(read_pfm(scan / "depths" / f"{path.name[:8]}.pfm").astype(np.float64))
    H, W = depths[0].shape
    cameras, images, points = {}, {}, {}
    obs: list[list[tuple[float, float, int]]] = [[] for _ in cams]
    pid = 0
    for (K, E), d in zip(cams, depths):
        ys, xs = np.mgrid[0:H:step, 0:W:step]
        z = d[ys, xs].ravel()
        pix = np.stack([xs.ravel(), ys.ravel(), np.ones(z.size)])[:, z > 0]
        world = E[:3, :3].T @ (np.linalg.inv(K) @ pix * z[z > 0] - E[:3, 3:])
        for X in world.T:
            track = []
            for j, ((Kj, Ej), dj) in enumerate(zip(cams, depths)):
                c = Ej[:3, :3] @ X + Ej[:3, 3]
                u, w = (Kj @ c)[:2] / c[2]
                ui, wi = round(u), round(w)
                if 0 <= ui < W and 0 <= wi < H and abs(dj[wi, ui] - c[2]) < 0.01 * c[2]:
                    track.append((j, len(obs[j])))
                    obs[j].append((u + 0.5, w + 0.5, pid))
            points[pid] = ColmapPoint(
                pid,
                X,
                np.array([128, 128, 128]),
                0.5,
                np.array([t[0] + 1 for t in track]),
                np.array([t[1] for t in track]),
            )
            pid += 1
    for v, (K, E) in enumerate(cams):
        fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2] + 0.5, K[1, 2] + 0.5
        params = [fx, fy, cx, cy, *extra] if model != "SIMPLE_PINHOLE" else [fx, cx, cy]
        cameras[v + 1] = ColmapCamera(v + 1, model, W, H, np.array(params))
        o = np.array(obs[v]).reshape(-1, 3)
        images[v + 1] = ColmapImage(
            v + 1,
            rotmat_to_qvec(E[:3, :3]),
            E[:3, 3],
            v + 1,
            f"view_{v:02d}.png",
            o[:, :2],
            o[:, 2].astype(np.int64),
        )
    m = ColmapModel(cameras, images, points)
    write_model(m, out / "sparse", ext)
    (out / "images").mkdir(parents=True, exist_ok=True)
    for v in range(len(cams)):
        data = (scan / "images" / f"{v:08d}.png").read_bytes()
        (out / "images" / f"view_{v:02d}.png").write_bytes(data)
    return m


def test_text_model_round_trips(synth: SynthDataset, tmp_path: Path) -> None:
    scan = synth.mvs / synth.scans[0]
    synth_to_colmap(scan, tmp_path / "colmap")
    views = colmap_to_mvs(tmp_path / "colmap", tmp_path / "out")
    assert [v.name for v in views] == [f"view_{v:02d}.png" for v in range(5)]
    for v in range(5):
        want = read_cam(scan / "cams" / f"{v:08d}_cam.txt")
        got = read_cam(tmp_path / "out" / "cams" / f"{v:08d}_cam.txt")
        np.testing.assert_allclose(got.K, want.K, rtol=1e-6)
        np.testing.assert_allclose(
            got.cam_from_world[:3, :3], want.cam_from_world[:3, :3], atol=1e-6
        )
        np.testing.assert_allclose(
            got.cam_from_world[:3, 3], want.cam_from_world[:3, 3], rtol=1e-6, atol=1e-4
        )
        depth = read_pfm(scan / "depths" / f"{v:08d}.pfm")
        assert got.depth_min <= depth[depth > 0].min() and got.depth_max >= depth.max()
        assert got.num_depth == 192
        assert (tmp_path / "out" / "images" / f"{v:08d}.png").read_bytes() == (
            scan / "images" / f"{v:08d}.png"
        ).read_bytes()
    pairs = read_pair(tmp_path / "out" / "pair.txt")
    assert all(len(p.sources) == 4 for p in pairs)
    mapping = json.loads((tmp_path / "out" / "views.json").read_text())
    assert mapping[2] == {
        "view": 2,
        "name": "view_02.png",
        "colmap_image_id": 3,
        "colmap_camera_id": 3,
    }
    assert check_dataset(build_dataset("mvsnet", tmp_path, scans=["out"])) == []


def test_binary_model_reads_like_text(synth: SynthDataset, tmp_path: Path) -> None:
    model = synth_to_colmap(synth.mvs / synth.scans[0], tmp_path / "a", step=8)
    write_model(model, tmp_path / "b", ".bin")
    text, binary = read_model(tmp_path / "a" / "sparse"), read_model(tmp_path / "b")
    assert binary.ext == ".bin" and text.ext == ".txt"
    for i in text.images:
        np.testing.assert_array_equal(text.images[i].qvec, binary.images[i].qvec)
        np.testing.assert_array_equal(text.images[i].xys, binary.images[i].xys)
        assert text.images[i].name == binary.images[i].name
    for p in text.points:
        np.testing.assert_array_equal(text.points[p].xyz, binary.points[p].xyz)
        np.testing.assert_array_equal(text.points[p].image_ids, binary.points[p].image_ids)
    cut = tmp_path / "b" / "points3D.bin"
    cut.write_bytes(cut.read_bytes()[:-7])
    with pytest.raises(DataError, match="points3D.bin.*truncated"):
        read_model(tmp_path / "b")


def test_distorted_cameras_are_refused_or_undistorted(synth: SynthDataset, tmp_path: Path) -> None:
    scan = synth.mvs / synth.scans[0]
    synth_to_colmap(scan, tmp_path / "c", model="OPENCV", extra=(0.05, -0.01, 0.0, 0.0), step=8)
    with pytest.raises(DataError) as err:
        colmap_to_mvs(tmp_path / "c", tmp_path / "out")
    assert "cameras.txt" in str(err.value) and "undistort" in str(err.value)
    assert "k1=0.05" in str(err.value)
    assert not (tmp_path / "out").exists()
    views = colmap_to_mvs(tmp_path / "c", tmp_path / "out", undistort=True)
    cam = read_cam(tmp_path / "out" / "cams" / "00000000_cam.txt")
    assert cam.K[0, 1] == 0 and len(views) == 5
    zero = tmp_path / "z"
    synth_to_colmap(scan, zero, model="OPENCV", extra=(0.0, 0.0, 0.0, 0.0), step=8)
    colmap_to_mvs(zero, tmp_path / "plain")  # zero distortion is a pinhole camera


def test_failure_half_way_writes_nothing(synth: SynthDataset, tmp_path: Path) -> None:
    synth_to_colmap(synth.mvs / synth.scans[0], tmp_path / "m", step=8)
    (tmp_path / "m" / "images" / "view_03.png").unlink()
    with pytest.raises(MissingFileError, match="view_03.png"):
        colmap_to_mvs(tmp_path / "m", tmp_path / "out")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m"]


def test_cli(synth: SynthDataset, tmp_path: Path) -> None:
    synth_to_colmap(synth.mvs / synth.scans[1], tmp_path / "m", step=8)
    done = run_cli("colmap2mvs", str(tmp_path / "m"), str(tmp_path / "out"), "--margin", "0.2")
    assert done.returncode == 0, done.stderr
    assert "depth_min" in done.stdout and "wrote 5 views" in done.stdout
    assert len(build_dataset("mvsnet", tmp_path, scans=["out"])) == 5
