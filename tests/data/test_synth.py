"""Synthetic scenes: exact, photo-consistent, deterministic, readable by any MVSNet reader."""

from __future__ import annotations

import hashlib
import shutil
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from plyfile import PlyData

from mvskit.cli import main
from mvskit.data import build_dataset
from mvskit.io import read_image, read_pfm
from mvskit.synth import SynthDataset, generate
from tests.data.conftest import run_cli


def official_cam(path: Path) -> tuple[np.ndarray, np.ndarray, list[float]]:
    """An MVSNet reader written the way the official loaders read cam files."""
    lines = [line.rstrip() for line in path.read_text().splitlines()]
    E = np.fromstring(" ".join(lines[1:5]), dtype=np.float32, sep=" ").reshape(4, 4)
    K = np.fromstring(" ".join(lines[7:10]), dtype=np.float32, sep=" ").reshape(3, 3)
    return K.astype(np.float64), E.astype(np.float64), [float(x) for x in lines[11].split()]


def sample_inverse_depth(depth: np.ndarray, u: np.ndarray, v: np.ndarray):
    """Bilinear interpolation of 1/depth (exact on planes) where all 4 neighbours hit."""
    H, W = depth.shape
    u0, v0 = np.floor(u).astype(int), np.floor(v).astype(int)
    ok = (u0 >= 0) & (v0 >= 0) & (u0 + 1 < W) & (v0 + 1 < H)
    u0, v0 = np.clip(u0, 0, W - 2), np.clip(v0, 0, H - 2)
    a, b = u - u0, v - v0
    c = [depth[v0, u0], depth[v0, u0 + 1], depth[v0 + 1, u0], depth[v0 + 1, u0 + 1]]
    ok &= np.all([x > 0 for x in c], axis=0)
    c = [np.where(ok, x, 1.0) for x in c]
    inv = (1 - a) * (1 - b) / c[0] + a * (1 - b) / c[1] + (1 - a) * b / c[2] + a * b / c[3]
    return np.where(ok, 1.0 / inv, 0.0), ok


def project(scan: Path, i: int, j: int):
    """Reference pixels of view i moved into view j: (u, v, z in j) and i's depth, with
    an MVSNet reader of the camera files written here."""
    Ki, Ei, _ = official_cam(scan / "cams" / f"{i:08d}_cam.txt")
    Kj, Ej, _ = official_cam(scan / "cams" / f"{j:08d}_cam.txt")
    di = read_pfm(scan / "depths" / f"{i:08d}.pfm").astype(np.float64)
    H, W = di.shape
    v, u = np.mgrid[0:H, 0:W]
    pix = np.stack([u.ravel(), v.ravel(), np.ones(H * W)])
    world = Ei[:3, :3].T @ (np.linalg.inv(Ki) @ pix * di.ravel() - Ei[:3, 3:])
    cam = Ej[:3, :3] @ world + Ej[:3, 3:]
    p = Kj @ cam
    return p[0] / p[2], p[1] / p[2], cam[2], di, world


def test_depth_is_consistent_across_views(synth: SynthDataset) -> None:
    for scan in synth.scans:
        root = synth.mvs / scan
        n = len(list((root / "cams").glob("*_cam.txt")))
        for i in range(n):
            Ki, Ei, line = official_cam(root / "cams" / f"{i:08d}_cam.txt")
            di = read_pfm(root / "depths" / f"{i:08d}.pfm").astype(np.float64)
            assert di[di > 0].min() >= line[0] and di.max() <= line[-1]
            H, W = di.shape
            v, u = np.mgrid[0:H, 0:W]
            pix = np.stack([u.ravel(), v.ravel(), np.ones(H * W)])
            world = Ei[:3, :3].T @ (np.linalg.inv(Ki) @ pix * di.ravel() - Ei[:3, 3:])
            for j in range(n):
                if j == i:
                    continue
                Kj, Ej, _ = official_cam(root / "cams" / f"{j:08d}_cam.txt")
                dj = read_pfm(root / "depths" / f"{j:08d}.pfm").astype(np.float64)
                cam = Ej[:3, :3] @ world + Ej[:3, 3:]
                p = Kj @ cam
                sampled, ok = sample_inverse_depth(dj, p[0] / p[2], p[1] / p[2])
                rel = np.abs(sampled - cam[2]) / cam[2]
                visible = ok & (rel < 1e-2) & (di.ravel() > 0)
                assert visible.mean() > 0.5, (scan, i, j, visible.mean())
                assert np.median(rel[visible]) < 1e-6, (scan, i, j, np.median(rel[visible]))


def test_views_are_photo_consistent(synth: SynthDataset) -> None:
    """Where a reference pixel is visible in a source, the colours agree far better than
    random pixel pairs (texture in world space, Lambertian shading)."""
    root = synth.mvs / synth.scans[0]
    u, v, z, d0, _ = project(root, 0, 1)
    d1 = read_pfm(root / "depths" / "00000001.pfm").astype(np.float64)
    im0 = read_image(root / "images" / "00000000.png").astype(np.float64)
    im1 = read_image(root / "images" / "00000001.png").astype(np.float64)
    H, W = d0.shape
    uj, vj = np.round(u).astype(int), np.round(v).astype(int)
    inside = (uj >= 0) & (uj < W) & (vj >= 0) & (vj < H)
    uj, vj = np.clip(uj, 0, W - 1), np.clip(vj, 0, H - 1)
    visible = inside & (np.abs(d1[vj, uj] - z) < 0.005 * z)
    matched = np.abs(im0.reshape(-1, 3) - im1[vj, uj]).mean(axis=1)[visible]
    shuffled = np.abs(
        im0.reshape(-1, 3) - np.random.default_rng(0).permutation(im1.reshape(-1, 3))
    ).mean(axis=1)
    assert visible.mean() > 0.5
    assert np.median(matched) < 0.25 * np.median(shuffled)


def test_layouts_agree_and_cams_read(synth: SynthDataset) -> None:
    mvs = build_dataset("mvsnet", synth.mvs)
    dtu = build_dataset("dtu_train", synth.dtu, lights=[3])
    assert len(mvs) == len(dtu) == 10
    a, b = mvs[3], dtu[3]
    assert a.meta["view_ids"] == b.meta["view_ids"]
    assert (a.images == b.images).all() and (a.cam_from_world == b.cam_from_world).all()
    assert (a.intrinsics == b.intrinsics).all() and (a.depth == b.depth).all()
    low = build_dataset("dtu_train", synth.dtu, lights=[3], depth_source="low")[3]
    assert (low.depth[::4, ::4] == a.depth[::4, ::4]).all()
    assert len(build_dataset("dtu_train", synth.dtu)) == 70  # 7 lights


def test_ground_truth_cloud(synth: SynthDataset) -> None:
    ply = PlyData.read(str(synth.cloud(synth.scans[0])))
    v = ply["vertex"]
    assert ply.elements[0].name == "vertex" and not ply.text
    assert [p.name for p in v.properties] == ["x", "y", "z", "red", "green", "blue"]
    pts = np.stack([v["x"], v["y"], v["z"]], axis=1).astype(np.float64)
    assert len(pts) > 1000 and np.isfinite(pts).all()
    # every cloud point lies on a surface some view sees: check against view 0's depth
    K, E, _ = official_cam(synth.mvs / synth.scans[0] / "cams" / "00000000_cam.txt")
    d = read_pfm(synth.mvs / synth.scans[0] / "depths" / "00000000.pfm")
    cam = pts @ E[:3, :3].T + E[:3, 3]
    p = cam @ K.T
    u, w = np.round(p[:, 0] / p[:, 2]).astype(int), np.round(p[:, 1] / p[:, 2]).astype(int)
    inside = (u >= 0) & (u < d.shape[1]) & (w >= 0) & (w < d.shape[0])
    on = np.abs(d[w[inside], u[inside]] - cam[inside, 2]) < 0.01 * cam[inside, 2]
    assert on.mean() > 0.5


def _digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def test_deterministic_and_seeded(tmp_path: Path) -> None:
    a = generate(tmp_path / "a", scenes=2, views=3, size=(24, 32), seed=7, lights=1, progress=False)
    b = generate(tmp_path / "b", scenes=2, views=3, size=(24, 32), seed=7, lights=1, progress=False)
    c = generate(tmp_path / "c", scenes=1, views=3, size=(24, 32), seed=8, lights=1, progress=False)
    da, db, dc = _digest(a.root), _digest(b.root), _digest(c.root)
    assert da == db
    key = "mvs/scan1/images/00000000.png"
    assert da[key] != dc[key]


def test_memory_does_not_grow_with_the_number_of_scenes(tmp_path: Path) -> None:
    """Each scan is written once rendered: eight scenes peak about as high as one (NumPy
    allocations, traced; keeping every scan's frames until the end doubled it here)."""

    def peak(scenes: int) -> int:
        out = tmp_path / f"s{scenes}"
        tracemalloc.start()
        try:
            generate(out, scenes=scenes, views=3, size=(48, 64), lights=3, progress=False)
            return tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
            shutil.rmtree(out, ignore_errors=True)

    peak(1)  # one-time allocations (imports, caches) out of the way
    one, eight = peak(1), peak(8)
    assert eight < 1.3 * one, (one, eight)


def test_refuses_existing_output_and_bad_arguments(tmp_path: Path) -> None:
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "keep.txt").write_text("x")
    with pytest.raises(FileExistsError, match="taken"):
        generate(tmp_path / "taken", scenes=1, views=2, size=(16, 16), progress=False)
    assert (tmp_path / "taken" / "keep.txt").read_text() == "x"
    with pytest.raises(ValueError, match="views >= 2"):
        generate(tmp_path / "x", views=1, progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken"]


def test_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cli"
    done = run_cli(
        "synth",
        str(out),
        "--scenes",
        "1",
        "--views",
        "3",
        "--size",
        "16x24",
        "--seed",
        "3",
        "--lights",
        "2",
        "--quiet",
    )
    assert done.returncode == 0, done.stderr
    assert "wrote 1 scans x 3 views of 16x24" in done.stdout
    assert read_image(out / "mvs" / "scan1" / "images" / "00000002.png").shape == (16, 24, 3)
    assert len(list((out / "dtu" / "Rectified" / "scan1_train").iterdir())) == 6
    assert main(["synth", str(out), "--quiet"]) == 5  # the entry point's function
    assert "already exists" in capsys.readouterr().err
