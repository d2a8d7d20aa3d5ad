"""PLY files (atomic, streamable, readable by plyfile and open3d) and voxel grids."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from mvskit.fusion.voxel import VoxelGrid, voxel_downsample
from mvskit.io import DataError
from mvskit.io.ply import PlyWriter, read_ply, write_ply
from mvskit.kernel.interfaces.fuser import PointCloud


def _cloud(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return (rng.normal(size=(n, 3)) * 50).astype(np.float32), rng.integers(0, 256, (n, 3)).astype(
        np.uint8
    )


def test_round_trip_and_other_readers(tmp_path: Path) -> None:
    xyz, rgb = _cloud(257)
    path = write_ply(tmp_path / "a.ply", xyz, rgb)
    back = read_ply(path)
    assert np.array_equal(back.xyz, xyz.astype(np.float64)) and np.array_equal(back.rgb, rgb)
    from plyfile import PlyData

    v = PlyData.read(str(path))["vertex"]
    assert [p.name for p in v.properties] == ["x", "y", "z", "red", "green", "blue"]
    import open3d as o3d

    pcd = o3d.io.read_point_cloud(str(path))
    assert np.allclose(np.asarray(pcd.points), xyz)
    assert np.allclose(np.asarray(pcd.colors) * 255, rgb)


def test_streaming_writer_equals_one_shot(tmp_path: Path) -> None:
    xyz, rgb = _cloud(1000, 1)
    with PlyWriter(tmp_path / "s.ply") as ply:
        for i in range(0, 1000, 300):
            ply.add(torch.from_numpy(xyz[i : i + 300]), torch.from_numpy(rgb[i : i + 300]))
    write_ply(tmp_path / "o.ply", xyz, rgb)
    assert (tmp_path / "s.ply").read_bytes() == (tmp_path / "o.ply").read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o.ply", "s.ply"]


def test_failure_keeps_the_previous_file(tmp_path: Path) -> None:
    target = tmp_path / "keep.ply"
    write_ply(target, *_cloud(5))
    before = target.read_bytes()
    with pytest.raises(RuntimeError), PlyWriter(target) as ply:
        ply.add(*_cloud(7))
        raise RuntimeError("fusion failed half way")
    assert target.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["keep.ply"]


def test_bad_input_is_named(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        write_ply(tmp_path / "x.ply", np.zeros((4, 2)))
    with pytest.raises(ValueError, match="colours"):
        write_ply(tmp_path / "x.ply", np.zeros((4, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="scaling by 255"):
        write_ply(tmp_path / "x.ply", np.zeros((2, 3)), np.full((2, 3), 0.7))
    write_ply(tmp_path / "f.ply", np.zeros((2, 3)), np.full((2, 3), 200.0))
    assert read_ply(tmp_path / "f.ply").rgb.tolist() == [[200] * 3] * 2
    (tmp_path / "bad.ply").write_text("not a ply\n")
    with pytest.raises(DataError, match="bad.ply"):
        read_ply(tmp_path / "bad.ply")
    with pytest.raises(FileNotFoundError, match="missing.ply"):
        read_ply(tmp_path / "missing.ply")


def test_voxel_grid_is_chunking_invariant() -> None:
    xyz, rgb = _cloud(5000, 2)
    cloud = PointCloud(torch.from_numpy(xyz), torch.from_numpy(rgb), torch.arange(5000) % 7)
    whole = voxel_downsample(cloud, 10.0)
    grid = VoxelGrid(10.0)
    for i in range(0, 5000, 777):
        grid.add(
            PointCloud(cloud.xyz[i : i + 777], cloud.rgb[i : i + 777], cloud.view[i : i + 777])
        )
    parts = grid.cloud()
    assert torch.allclose(parts.xyz, whole.xyz, atol=1e-5) and torch.equal(parts.rgb, whole.rgb)
    assert torch.equal(parts.view, whole.view)


def test_voxel_means_by_hand() -> None:
    xyz = torch.tensor([[0.1, 0.1, 0.1], [0.3, 0.5, 0.9], [1.5, 0.2, 0.2], [-0.5, 0.0, 0.0]])
    rgb = torch.tensor([[10, 0, 0], [21, 0, 255], [7, 7, 7], [1, 2, 3]], dtype=torch.uint8)
    out = voxel_downsample(PointCloud(xyz, rgb, torch.tensor([3, 1, 2, 0])), 1.0)
    want = torch.tensor([[-0.5, 0.0, 0.0], [0.2, 0.3, 0.5], [1.5, 0.2, 0.2]])
    assert torch.allclose(out.xyz, want)
    assert out.rgb.tolist() == [[1, 2, 3], [16, 0, 128], [7, 7, 7]]  # 15.5 -> 16, 127.5 -> 128
    assert out.view.tolist() == [0, 1, 2]
    with pytest.raises(ValueError, match="positive"):
        VoxelGrid(0.0)
